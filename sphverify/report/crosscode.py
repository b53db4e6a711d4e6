"""The report's cross-code page: per case that another code's scored runs reach (studies with a
runner, or runs of ``sphverify score``), our schemes and theirs on one figure per metric (error
against resolution and against the time loop's cost), the table of their errors at equal
resolution and equal cost, and the verdict rows of each code's studies.

Nothing new is measured: the runs are the studies' own; the only computation is the log-log
slope of each line (the observed order over all its points) and the log-log interpolation of
an error at another line's cost (``sphverify.frontier.loglog_interpolate``, between measured costs
only: no extrapolation).
"""
from __future__ import annotations

import math
import sys
from collections import defaultdict

import numpy as np

from .layout import Table

OURS = "sphverify"
COST = "run_time_s"


def run_code(run) -> str:
    """The code a run is of: the scored code's name, else ours."""
    return str(run.config.get("code") or OURS)


def lines_of(study) -> dict:
    """The study's ok runs in lines of equal configuration but resolution: (code, label) ->
    runs sorted by resolution; the label names the code, the study and the other axes."""
    out = defaultdict(list)
    others = [a for a in study.axes if a != "resolution"]
    for r in study.ok_runs():
        if "resolution" not in r.config:
            continue
        code = run_code(r)
        parts = [f"{a}={r.point.get(a, r.config.get(a))}" for a in others]
        if "scheme" not in study.axes:
            parts.insert(0, f"scheme={r.config.get('scheme')}")
        out[(code, f"{code}: {', '.join(parts)} [{study.name}]")].append(r)
    return {k: sorted(v, key=lambda r: float(r.config["resolution"])) for k, v in out.items()}


def metric_value(run, metric):
    """A run's value of ``metric``: its final value, or its scalar summary; None if absent."""
    for key in (f"final_{metric}", metric):
        v = run.scalars.get(key)
        if v is not None and math.isfinite(v):
            return float(v)
    return None


def slope(xs, ys) -> float:
    """Least-squares slope of -log y against log x (an observed order), NaN below two points."""
    ok = [(x, y) for x, y in zip(xs, ys) if x and y and x > 0 and y > 0]
    if len(ok) < 2:
        return math.nan
    x, y = np.log([p[0] for p in ok]), np.log([p[1] for p in ok])
    return float(-np.polyfit(x, y, 1)[0])


def case_groups(studies) -> dict:
    """Case name -> its studies, for the cases with runs of another code."""
    by_case = defaultdict(list)
    for s in studies:
        if s.case:
            by_case[s.case].append(s)
    return {case: ss for case, ss in by_case.items()
            if any(run_code(r) != OURS for s in ss for r in s.ok_runs())}


def metrics_of(case_obj, studies) -> list:
    wanted = list(getattr(case_obj, "report_metrics", ()) or getattr(case_obj, "expected_order", {}))
    return [m for m in wanted if any(metric_value(r, m) is not None for s in studies for r in s.ok_runs())]


def comparison_rows(studies, metric) -> list:
    """Per line: code, label, (resolution: error) points, observed slope, and per other code's
    line the error interpolated at this line's finest run's cost."""
    lines = {}
    for s in studies:
        lines.update(lines_of(s))
    rows = []
    for (code, label), runs in lines.items():
        pts = [(float(r.config["resolution"]), metric_value(r, metric), r.scalars.get(COST)) for r in runs]
        pts = [p for p in pts if p[1] is not None]
        if not pts:
            continue
        rows.append({"code": code, "label": label, "points": pts, "order": slope([p[0] for p in pts],
                                                                                  [p[1] for p in pts])})
    from sphverify.frontier import loglog_interpolate

    for row in rows:
        res, err, cost = row["points"][-1]
        row["at_cost"] = {}
        for other in rows:
            if other["code"] == row["code"] or cost is None or not math.isfinite(cost):
                continue
            c = [p[2] for p in other["points"]]
            e = [p[1] for p in other["points"]]
            if len(c) < 2 or not all(v and math.isfinite(v) and v > 0 for v in c + e):
                continue
            if not min(c) <= cost <= max(c):  # no extrapolation: a power law of two noisy costs can say anything
                row["at_cost"][other["label"]] = (math.nan, f"outside its costs {min(c):.3g}-{max(c):.3g} s")
                continue
            try:
                value, extrapolated, _ = loglog_interpolate(c, e, cost)
            except ValueError:
                continue
            row["at_cost"][other["label"]] = (value, "")
    return rows


def crosscode_section(w, studies, verdicts=None):
    """The page (nothing when no case has another code's runs)."""
    groups = case_groups(studies)
    w.heading("Cross-code comparison", 1)
    if not groups:
        w.note("no scored runs of another code (a study with runner = \"pysph\", or sphverify score into a study "
               "folder); see docs/external_codes.md")
        return
    from sphverify.verdicts import study_rows

    for case, ss in sorted(groups.items()):
        case_obj = ss[0].case_object
        w.heading(f"{case}: {', '.join(sorted({run_code(r) for s in ss for r in s.ok_runs()}))}", 2)
        for metric in metrics_of(case_obj, ss):
            fig = crosscode_figure(case, ss, metric, case_obj)
            w.figure(fig, f"{case}: {metric} of each code's runs against resolution and against the time loop's "
                          "wall time (solid: sphverify, dashed: other codes)")
            import matplotlib.pyplot as plt

            plt.close(fig)
            rows = comparison_rows(ss, metric)
            w.table(Table(["code", "line", "resolution: error", "observed order (log-log slope, all points)",
                           "finest run's cost s", "other code's error at that cost"],
                          [[r["code"], r["label"], ", ".join(f"{int(p[0])}: {p[1]:.3g}" for p in r["points"]),
                            f"{r['order']:.2f}", _g(r["points"][-1][2]),
                            "; ".join(f"{k}: {x or format(v, '.3g')}" for k, (v, x) in r["at_cost"].items()) or "-"]
                           for r in rows],
                          title=f"{case}, {metric}: errors at equal resolution and equal cost"))
        rows = []
        for s in ss:
            code = ", ".join(sorted({run_code(r) for r in s.ok_runs()})) or "?"
            for v in study_rows(s.path):
                rows.append([code, s.name, *v.as_list()])
        if rows:
            w.table(Table(["code", "study", "claim", "expected", "observed", "verdict", "source"], rows,
                          title=f"{case}: the verdict rows of each code's studies",
                          row_status=[{"PASS": "pass", "FAIL": "fail"}.get(r[5], "warn") for r in rows]))


def _g(v):
    return "-" if v is None or not math.isfinite(v) else f"{v:.3g}"


def crosscode_figure(case, studies, metric, case_obj=None):
    from .figures import new_figure, tidy_log_axes

    fig = new_figure(f"{case}: {metric}, sphverify and other codes", "error against resolution and against cost")
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    lines = {}
    for s in studies:
        lines.update(lines_of(s))
    from .style import legend_outside, order_text, reference_slopes, series_style

    all_pts = []
    for (code, label), runs in lines.items():
        pts = [(float(r.config["resolution"]), metric_value(r, metric), r.scalars.get(COST)) for r in runs]
        pts = [p for p in pts if p[1] is not None and p[1] > 0]
        if not pts:
            continue
        all_pts += pts
        # one colour per line on every page (the report's style module); our code solid, others dashed
        style = dict(series_style(label), ls="-" if code == OURS else "--", marker="o" if code == OURS else "s")
        order = slope(*zip(*[p[:2] for p in pts])) if len(pts) >= 2 else math.nan
        ax1.plot([p[0] for p in pts], [p[1] for p in pts], label=f"{label} ({order_text(order, len(pts))})",
                 **style)
        if not any(p[2] is not None and math.isfinite(p[2]) and p[2] > 0 for p in pts):
            ax2.plot([], [], label=f"{label} ({order_text(order, len(pts))}; no cost recorded)", **style)
        costed = [p for p in pts if p[2] is not None and math.isfinite(p[2]) and p[2] > 0]
        if costed:
            ax2.plot([p[2] for p in costed], [p[1] for p in costed],
                     label=f"{label} ({order_text(order, len(pts))})", **style)
    for ax, xlabel in ((ax1, "resolution (particles per unit length)"), (ax2, "time loop wall time (s)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        tidy_log_axes(ax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(metric)
        ax.grid(True, which="both", alpha=0.3)
    if all_pts:
        # error falls as resolution rises: reference slopes -1 and -2 against resolution
        reference_slopes(ax1, [p[0] for p in all_pts], [p[1] for p in all_pts], orders=(-1, -2))
    ax1.set_title("error against resolution")
    ax2.set_title("error against cost")
    legend_outside(ax2, fontsize=6)  # one legend for both panels: a line has one style on both
    return fig


def markdown(studies) -> str:
    """The page's tables as markdown: per case and metric each line's errors per resolution (and
    cost), its slope and the other codes' error at its finest cost; then the verdict rows."""
    from sphverify.verdicts import study_rows

    out = []
    for case, ss in sorted(case_groups(studies).items()):
        for metric in metrics_of(ss[0].case_object, ss):
            out += [f"\n### {case}, {metric} (final value)\n",
                    "| code: line | resolution: error (time loop s) | log-log slope | other code's error at this line's "
                    "finest cost |", "|---|---|---|---|"]
            for r in comparison_rows(ss, metric):
                pts = ", ".join(f"{int(p[0])}: {p[1]:.3g} ({_g(p[2])} s)" for p in r["points"])
                at = "; ".join(f"{k}: {x or format(v, '.3g')}" for k, (v, x) in r["at_cost"].items()) or "-"
                out.append(f"| {r['label']} | {pts} | {r['order']:.2f} | {at} |")
        out.append(f"\n### {case}: verdict rows\n")
        for s in ss:
            out += [f"- [{s.name}] {v.claim}: expected {v.expected}; observed {v.observed}; **{v.verdict}**"
                    for v in study_rows(s.path)]
    return "\n".join(out)


def main(argv=None) -> int:
    """``python -m sphverify.report.crosscode [--reports DIR]``: the page's tables as markdown."""
    import argparse
    from pathlib import Path

    from . import discover
    from .data import load_study_data

    p = argparse.ArgumentParser(prog="python -m sphverify.report.crosscode", allow_abbrev=False,
                                description="The cross-code page's tables (markdown) of a reports folder.")
    p.add_argument("--reports", default="reports", help="reports folder (default: reports)")
    args = p.parse_args(argv)
    if not Path(args.reports).is_dir():
        print(f"sphverify: error: --reports: folder {args.reports!r} does not exist", file=sys.stderr)
        return 2
    print(markdown([load_study_data(d) for d in discover(Path(args.reports)).studies]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
