"""Verification report: ``sphverify report`` reads what the studies wrote under ``reports/`` and
builds ``reports/index.html`` (self-contained: figures embedded as base64 PNG, CSS inline, no
external reference, opens offline) and ``reports/report.pdf`` (matplotlib PdfPages, A4
landscape: a title page, then the same figures and tables as the HTML; a bookmark per section and
sub-section, added with pypdf). Every figure takes its style from ``sphverify.report.style``;
docs/report.md describes what the pages show.

Nothing is computed but fits and plots: the report only reads datasets.

What is read (each section is skipped, with a note, when its files do not exist):

- ``studies/<name>/combined.nc`` and ``runs/*.nc`` of every sweep (``sphverify.sweep``): per
  study the setup (case, fixed options, swept axes, provenance), convergence plots (error
  against the particle spacing on log-log axes, one line per value of the other axes, fitted
  orders of ``sphverify.convergence`` in the legend, a slope triangle of the expected order),
  the energy budget of a representative run (the one with the most particles; the first of
  equals in grid order), case-specific time series, work-precision (error against the time
  loop's wall time and against particle-steps, Pareto front of ``sphverify.convergence``), a
  table of every run, and particle plots (pressure at the first / middle / last snapshot) of
  the runs that recorded snapshots (``snapshot`` dimension in the run file, or files in
  ``studies/<name>/snapshots/``);
- the CI thresholds file: every threshold evaluated (``sphverify.check.evaluate``) on every
  study folder, with its value, bound, margin and PASS / FAIL, and thresholds no run matches;
- ``consistency/consistency.nc`` (+ ``claims.md`` or ``consistency.md``): the claims table,
  fitted orders and errors against h;
- ``stability/stability.nc`` (+ ``stability.png``): the largest stable CFL table and figure;
- ``bench/*.nc``: ns per pair and particle-steps per second;
- ``workprecision/*.nc`` (+ ``*.png``): the datasets' contents and figures.

Derived metrics (added to a copy of a combined dataset so that the convergence functions apply):
``decay_rate_error = |decay_rate_ratio - 1|``, ``frequency_error = |frequency_ratio - 1|``,
``particle_steps = n_particles * n_steps``.
"""
from __future__ import annotations

import argparse
import datetime
import html
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from matplotlib.backends.backend_pdf import PdfPages

from sphverify.config import ConfigError
from sphverify.io import atomic_path, atomic_write

from .common import DEFAULT_REPORTS, DEFAULT_THRESHOLDS, HTML_FILE, PDF_FILE, _style
from .layout import ReportWriter, Table, display_path
from .data import StudyData, load_study_data
from .crosscode import crosscode_section  # another code's runs beside ours
from .sections import (bench_section, consistency_section, stability_section, study_section, threshold_rows,
                       threshold_summary, thresholds_section, verdict_section, workprecision_section)

# the package's parts, re-exported so that ``sphverify.report.X`` keeps working
from .common import *  # noqa: E402,F401,F403
from .layout import *  # noqa: E402,F401,F403
from .data import *  # noqa: E402,F401,F403
from .figures import *  # noqa: E402,F401,F403
from .sections import *  # noqa: E402,F401,F403


@dataclass
class Discovered:
    studies: list
    consistency: Path | None
    stability: Path | None
    bench: list
    workprecision: Path | None


def discover(reports_dir: Path) -> Discovered:
    """What a reports folder holds, by the results layout (``sphverify.results``), relative to
    ``reports_dir`` instead of ``reports/``."""
    from sphverify import results as R

    def under(p):  # a layout path re-rooted at reports_dir
        return Path(reports_dir) / Path(p).relative_to(R.REPORTS_DIR)

    studies_root = under(R.STUDIES_DIR)
    studies = sorted(d for d in studies_root.iterdir() if d.is_dir() and
                     ((d / R.COMBINED_FILE).is_file() or any((d / R.RUNS_DIR).glob("*.nc")))) \
        if studies_root.is_dir() else []
    # the full study of `make verify` when it exists, else the quick one of `make study`
    cons = next((p for p in (under(R.CONSISTENCY_FULL), under(R.CONSISTENCY_QUICK)) if p.is_file()), None)
    stab = under(R.STABILITY_FILE)
    bench_dir, wp = under(R.BENCH_DIR), under(R.WORKPRECISION_DIR)
    bench = sorted(bench_dir.glob("*.nc")) if bench_dir.is_dir() else []
    has_wp = wp.is_dir() and (any(wp.glob("*.nc")) or any(wp.glob("*.png")))
    return Discovered(studies, cons, stab if stab.is_file() else None, bench, wp if has_wp else None)


def _resolve_thresholds(thresholds) -> list[Path]:
    """The thresholds files to evaluate: the given ones, or by default every
    ``thresholds*.toml`` of the shipped reference data."""
    if thresholds is None:
        return []
    if isinstance(thresholds, (str, Path)):
        thresholds = [thresholds]
    out = []
    for t in thresholds:
        if str(t) == DEFAULT_THRESHOLDS:
            from sphverify.check import DEFAULT_THRESHOLDS as shipped

            out.extend(sorted(Path(shipped).parent.glob("thresholds*.toml")))
        else:
            out.append(Path(t))
    return out


def _section(w, title, fn, *args, strict=False, progress=None):
    """Run a section; an error becomes a note in the report (or is raised with ``strict``)."""
    try:
        fn(w, *args)
    except Exception as e:
        if strict:
            raise
        if w.section != title:
            w.heading(title, 1)
        w.note(f"could not render this section: {type(e).__name__}: {e}")
    if progress is not None:
        progress.step_done(title)


def add_bookmarks(pdf_path, outline) -> None:
    """A PDF outline (bookmarks) from ``outline`` ``[(level, title, page index)]``: level 1
    entries at the top, level 2 under the level 1 before them. matplotlib's PdfPages writes no
    outline, so pypdf adds it to the finished file (rewritten in place)."""
    from pypdf import PdfReader, PdfWriter

    reader = PdfReader(str(pdf_path))
    writer = PdfWriter(clone_from=reader)
    n = len(writer.pages)
    parent = None
    for level, text, page in outline:
        page = min(max(int(page), 0), n - 1)
        if level == 1:
            parent = writer.add_outline_item(title=text, page_number=page)
        elif level == 2:
            writer.add_outline_item(title=text, page_number=page, parent=parent)
    writer.page_mode = "/UseOutlines"  # a viewer opens with the bookmarks shown
    with open(pdf_path, "wb") as f:
        writer.write(f)


def _weights(studies, found) -> dict:
    """Relative cost of each section of the report (a study: its figures, about one per run)."""
    w = {"Verdicts": 2.0}
    for s in studies:
        w[f"Study {s.name} ({s.case or 'unknown case'})"] = 2.0 + len(s.runs)
    w["Cross-code comparison"] = 1.0
    w["CI thresholds"] = 1.0
    for flag, name, weight in ((found.consistency, "Operator consistency", 3.0),
                               (found.stability, "Time-step stability", 1.0),
                               (found.bench, "Benchmarks", 1.0 + len(found.bench or [])),
                               (found.workprecision, "Work-precision studies", 2.0)):
        if flag:
            w[name] = weight
    return w


def build_report(reports_dir="reports", thresholds=DEFAULT_THRESHOLDS, out_html=None, out_pdf=None,
                 strict=False, progress: bool = False) -> tuple[Path, Path]:
    """Build ``<reports_dir>/index.html`` and ``<reports_dir>/report.pdf`` (or ``out_html`` /
    ``out_pdf``) from the datasets under ``reports_dir`` (module docstring). ``thresholds``:
    the CI thresholds file (None: no threshold section). With ``strict`` an error in a section
    is raised instead of being reported in the document; ``progress``: one line per section on
    stderr with an estimate of the time left. Returns (html_path, pdf_path)."""
    from sphverify.check import load_thresholds
    from sphverify.provenance import git_commit

    reports_dir = Path(reports_dir)
    html_path = Path(out_html) if out_html else reports_dir / HTML_FILE
    pdf_path = Path(out_pdf) if out_pdf else reports_dir / PDF_FILE
    found = discover(reports_dir)
    studies = []
    for d in found.studies:
        try:
            studies.append(load_study_data(d))
        except ConfigError:  # a damaged, edited or stale dataset: refused, never reported as empty
            raise
        except Exception as e:
            if strict:
                raise
            studies.append(StudyData(d.name, d, None, "", [], {}, {}, f"unreadable: {type(e).__name__}: {e}"))

    by_file, t_errors = {}, {}
    for threshold_path in _resolve_thresholds(thresholds):
        try:
            by_file[threshold_path] = threshold_rows(load_thresholds(threshold_path), found.studies)
        except Exception as e:
            if strict:
                raise
            t_errors[threshold_path] = f"{type(e).__name__}: {e}"
    t_error = "; ".join(f"{p}: {e}" for p, e in t_errors.items()) or ("no thresholds file given" if not by_file
                                                                      else None)
    from sphverify.verdicts import all_rows

    try:
        verdicts = all_rows(found.studies, by_file, found.consistency)
    except ConfigError:  # a damaged, edited or stale dataset: refused, not "0 claims"
        raise
    except Exception:
        if strict:
            raise
        verdicts = []

    from sphverify.progress import StepProgress

    from .layout import set_path_display
    from .style import reset_styles

    reset_styles()  # colours assigned afresh, then fixed for the whole report
    set_path_display(reports_dir)  # no absolute path of this machine in the text
    steps = StepProgress("report", _weights(studies, found), enabled=progress)
    title = "sphverify verification report"
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    import sphverify

    info = [("generated", now), ("sphverify", f"{sphverify.__version__}, commit {git_commit()}"),
            ("reports folder", display_path(reports_dir)),
            ("studies", "\n".join(f"{s.name} ({s.case}, {len(s.runs)} runs, {len(s.ok_runs())} ok)" for s in studies)
             or "none found under studies/"),
            ("CI thresholds", "\n".join(f"{Path(str(p)).name}: {threshold_summary(rs)}" for p, rs in by_file.items())
             if by_file else t_error),
            ("operator consistency", display_path(found.consistency) if found.consistency else "not run"),
            ("stability", display_path(found.stability) if found.stability else "not run"),
            ("benchmarks", ", ".join(p.name for p in found.bench) or "not run"),
            ("work-precision", display_path(found.workprecision) if found.workprecision else "not run")]

    with _style(), atomic_path(pdf_path) as pdf_tmp:
        pdf = PdfPages(pdf_tmp, metadata={"Title": title, "Creator": "sphverify.report"})  # the ownership mark
        try:
            w = ReportWriter(pdf, title)
            _section(w, "Verdicts", verdict_section, verdicts, strict=strict, progress=steps)
            w.heading("About this report", 1)
            w.table(Table(["item", "value"], [[k, v] for k, v in info], title=title))
            if not studies:
                w.heading("Studies", 1)
                w.note(f"no study folder under {reports_dir / 'studies'} (run `sphverify sweep studies/NAME.toml`).")
            for s in studies:
                _section(w, f"Study {s.name} ({s.case or 'unknown case'})", study_section, s, strict=strict,
                         progress=steps)
            _section(w, "Cross-code comparison", crosscode_section, studies, strict=strict, progress=steps)
            _section(w, "CI thresholds", thresholds_section, by_file, t_errors, strict=strict, progress=steps)
            if found.consistency:
                _section(w, "Operator consistency", consistency_section, found.consistency, strict=strict,
                         progress=steps)
            if found.stability:
                _section(w, "Time-step stability", stability_section, found.stability, strict=strict,
                         progress=steps)
            if found.bench:
                _section(w, "Benchmarks", bench_section, found.bench, strict=strict, progress=steps)
            if found.workprecision:
                _section(w, "Work-precision studies", workprecision_section, found.workprecision, strict=strict,
                         progress=steps)
            w.finish()
        finally:
            pdf.close()
        add_bookmarks(pdf_tmp, w.outline)

    from sphverify.claims import GROUP_TITLES
    from sphverify.verdicts import group_counts

    counts = group_counts(verdicts)
    summary = "; ".join(f"{GROUP_TITLES[g]} {c['PASS']} PASS, {c['FAIL']} FAIL, {c['INCONCLUSIVE']} INCONCLUSIVE"
                        for g, c in counts.items())
    header = (f"<header><h1>{html.escape(title)}</h1>"
              + f"<p class=\"summary\">{html.escape(summary)} &middot; generated {html.escape(now)} &middot; PDF version: "
              + f"{html.escape(os.path.relpath(pdf_path, html_path.parent))}</p></header>")
    atomic_write(html_path, w.html_document(header).encode("utf-8"), record=True)  # + its ownership record
    return html_path, pdf_path


def cli_main(argv: list[str]) -> int:
    """``sphverify report [--reports DIR] [--thresholds FILE] [--out-html F] [--out-pdf F]``."""
    p = argparse.ArgumentParser(prog="sphverify report", allow_abbrev=False,
                                description="Build reports/index.html and reports/report.pdf from the datasets "
                                            "under reports/ (studies, thresholds, consistency, stability, bench).")
    p.add_argument("--reports", default=DEFAULT_REPORTS, metavar="DIR", help="reports folder (default: reports)")
    p.add_argument("--thresholds", action="append", default=None, metavar="FILE",
                   help="a CI thresholds file; repeat for several (default: every reference_data/thresholds*.toml)")
    p.add_argument("--out-html", default=None, metavar="FILE", help="default: DIR/index.html")
    p.add_argument("--out-pdf", default=None, metavar="FILE", help="default: DIR/report.pdf")
    p.add_argument("--quiet", action="store_true", help="no progress lines (one per section, with the time left)")
    args = p.parse_args(argv)
    if not Path(args.reports).is_dir():
        raise ConfigError(f"--reports: folder {args.reports!r} does not exist")
    from sphverify.check import load_thresholds

    for t in _resolve_thresholds(args.thresholds or DEFAULT_THRESHOLDS):
        try:
            load_thresholds(t)  # a missing or invalid file is refused before any work
        except ConfigError as e:
            raise ConfigError(f"--thresholds: {e}") from None
    html_path, pdf_path = build_report(args.reports, args.thresholds or DEFAULT_THRESHOLDS, args.out_html,
                                       args.out_pdf, progress=not args.quiet)
    print(json.dumps({"html": str(html_path), "pdf": str(pdf_path)}))
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
