"""The verification report (sphverify.report): built from a small synthetic reports folder with
the structure the sweep, the consistency study, the stability study and the benchmark write
(no solver run), it must be self-contained HTML with embedded PNGs, a multi-page PDF, and list
every CI threshold."""
import json
import re
import textwrap

import numpy as np
import pytest
import xarray as xr

from sphverify.check import load_thresholds
from sphverify.io import write_dataset
from sphverify.report import build_report, cli_main
from sphverify.sweep import combine_study, parse_study, plan_runs, run_path

THRESHOLDS = """
[[threshold]]
case = "taylor-green"
metric = "velocity_error_l1"
origin = "regression"
max = 0.05
where = { hdx = 2.0, resolution = 32 }
note = "synthetic: passes"

[[threshold]]
case = "taylor-green"
metric = "pressure_error_l1"
origin = "theory"
max = 1e-6
where = { hdx = 1.5 }
note = "synthetic: fails"

[[threshold]]
case = "taylor-green"
metric = "velocity_error_l1"
statistic = "observed_order"
origin = "order"
min = 1.5
note = "synthetic: order 2 per line"

[[threshold]]
case = "hydrostatic"
metric = "pressure_error_l2_interior"
origin = "theory"
max = 0.01
note = "synthetic: no hydrostatic run in the reports"
"""


def fake_run(run, n_times=6, snapshots=0):
    """A run dataset as sphverify.runner writes it (Taylor-Green variables), made up: the
    velocity error is C(hdx) / resolution^2 (order 2), the energies decay smoothly."""
    config = run.config
    t = np.linspace(0.0, config.t_end, n_times)
    c = {1.5: 0.5, 2.0: 0.2}[float(config.hdx)]
    res = int(config.resolution)
    ek = 0.25 * np.exp(-2 * 8 * np.pi**2 / 100 * t)
    ev = 0.25 - ek
    data = {
        "kinetic_energy": ek, "internal_energy": 1e-3 * np.sin(t * 30) ** 2, "potential_energy": 0 * t,
        "viscous_dissipated_energy": ev, "diffusion_dissipated_energy": 0 * t,
        "energy_balance_residual": 1e-9 * t / config.t_end, "viscous_power": np.gradient(ev, t),
        "max_speed": np.exp(-8 * np.pi**2 / 100 * t) * (1 + 0.01 / res), "max_speed_exact": np.exp(-8 * np.pi**2 / 100 * t),
        "velocity_error_l1": c / res**2 * (t + 0.1) / (config.t_end + 0.1),
        "pressure_error_l1": 2 * c / res * (t + 0.1) / (config.t_end + 0.1),
    }
    ds = xr.Dataset({k: ("time", np.asarray(v, float)) for k, v in data.items()}, coords={"time": t})
    ds["decay_rate"] = -0.78
    ds["decay_rate_exact"] = -8 * np.pi**2 / 100
    ds["decay_rate_ratio"] = float(ds["decay_rate"] / ds["decay_rate_exact"])
    if snapshots:
        g = (np.arange(res) + 0.5) / res
        x, y = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        amp = np.exp(-8 * np.pi**2 / 100 * np.linspace(0, config.t_end, snapshots))[:, None]
        snap = {"x": np.tile(x, (snapshots, 1)), "y": np.tile(y, (snapshots, 1)),
                "u": -amp * np.cos(2 * np.pi * x) * np.sin(2 * np.pi * y), "v": amp * np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y),
                "pressure": -amp**2 / 4 * (np.cos(4 * np.pi * x) + np.cos(4 * np.pi * y)), "rho": 1 + 0 * amp * x,
                "free_surface": np.zeros((snapshots, x.size), np.int8)}
        for k, v in snap.items():
            ds[k] = (("snapshot", "particle"), v)
        ds = ds.assign_coords(snapshot_time=("snapshot", np.linspace(0, config.t_end, snapshots)))
    ds.attrs.update(case="taylor-green", status="ok", failure="{}", error="", config=json.dumps(config.resolved(), sort_keys=True),
                    wall_time_s=0.02 * res**2 / 100 + 1.0, run_time_s=0.02 * res**2 / 100, n_particles=res * res,
                    n_steps=10 * res, hdx=float(config.hdx), resolution=res, run_name=run.name)
    return ds


def synthetic_study(reports):
    study = parse_study({"case": "taylor-green", "name": "tg_synthetic", "description": "synthetic Taylor-Green study",
                         "fixed": {"scheme": "5", "viscosity": "mg", "background_pressure": 1.0, "t_end": 0.1,
                                   "n_outputs": 5},
                         "sweep": {"resolution": [16, 24, 32], "hdx": [1.5, 2.0]},
                         "convergence": {"metric": "velocity_error_l1", "against": "resolution", "expected_order": 2.0}},
                        output=reports / "studies" / "tg_synthetic")
    runs = plan_runs(study, threads=1)
    for run in runs:
        finest = run.point["resolution"] == 32 and run.point["hdx"] == 2.0
        write_dataset(fake_run(run, snapshots=3 if finest else 0), run_path(study, run))
    write_dataset(combine_study(study, runs), study.output / "combined.nc")


def synthetic_consistency(reports):
    ops, fields, hdx, res = ["grad-sym", "div"], ["p-even", "u-even"], [1.5, 2.0], [20, 40, 80]
    h = np.array(hdx)[:, None] / np.array(res)[None, :]
    err = np.full((2, 2, 2, 2, 2, 3), np.nan)  # operator, field, region, norm, hdx, resolution
    err[0, 0] = 3.0 * h**2
    err[1, 1] = 2.0 * h**2 + 1e-4
    dims = ("operator", "field", "region", "norm", "hdx", "resolution")
    ds = xr.Dataset({"error": (dims, err),
                     "order": (dims[:-1], np.where(np.isfinite(err[..., 0]), 2.0, np.nan))},
                    coords={"operator": ops, "field": fields, "region": ["interior", "surface"], "norm": ["l2", "linf"],
                            "hdx": hdx, "resolution": res, "h": (("hdx", "resolution"), h)})
    write_dataset(ds, reports / "consistency" / "consistency.nc")
    (reports / "consistency" / "claims.md").write_text(
        "Operator consistency study (quick).\n\n| claim | quantity | measured | expected | verdict |\n"
        "| --- | --- | --- | --- | --- |\n| 1 | interior order of grad-sym | 2.0 | 2 | agrees |\n"
        "| 3 | \\|div\\| at the surface | 0.5 | 1 | CONTRADICTS |\n")


def synthetic_bench_and_stability(reports):
    shape = (2, 1, 2)
    ds = xr.Dataset({k: (("resolution", "hdx", "threads"), np.arange(1.0, 5.0).reshape(shape) * s)
                     for k, s in (("ns_per_pair", 10.0), ("particle_steps_per_s", 1e6), ("n_particles", 1e4))},
                    coords={"resolution": [100, 200], "hdx": [1.3], "threads": [1, 2]})
    ds["cached_start_s"] = 1.1
    write_dataset(ds, reports / "bench" / "solver_bench.nc")
    dims = ("case", "scheme", "integrator", "viscosity", "diffusion")
    shape = (1, 2, 1, 1, 1)
    st = xr.Dataset({"max_stable_cfl": (dims, np.array([0.8, np.nan]).reshape(shape)),
                     "at_bound": (dims, np.zeros(shape, int)), "applicable": (dims, np.ones(shape, int))},
                    coords={"case": ["taylor-green"], "scheme": ["1", "5"], "integrator": ["rk4"], "viscosity": ["mg"],
                            "diffusion": ["none"]})
    write_dataset(st, reports / "stability" / "stability.nc")
    dims = ("case", "scheme", "resolution", "hdx")
    err = np.array([0.1, 0.05, 0.08, 0.2]).reshape(1, 2, 2, 1)
    cost = np.array([1.0, 2.0, 3.0, 0.5]).reshape(1, 2, 2, 1)
    wp = xr.Dataset({"error": (dims, err), "run_time_s": (dims, cost),
                     "on_front": (dims, np.array([1, 1, 0, 1]).reshape(1, 2, 2, 1)),
                     "status": (dims, np.full(err.shape, "ok"))},
                    coords={"case": ["taylor-green"], "scheme": ["1", "5"], "resolution": [20, 40], "hdx": [1.5]})
    write_dataset(wp, reports / "workprecision" / "workprecision.nc")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2))
    fig.add_subplot().plot([0, 1], [1, 0])
    fig.savefig(reports / "stability" / "stability.png", dpi=40)


def synthetic_failures(reports):
    """A study whose runs failed: one with an error and no data, one unstable (data up to the
    failure, no snapshots), as the sweep records them."""
    from sphverify.sweep import error_dataset

    study = parse_study({"case": "taylor-green", "name": "tg_failures",
                         "fixed": {"scheme": "5", "background_pressure": 1.0, "t_end": 0.1, "hdx": 2.0},
                         "sweep": {"resolution": [16, 24]}}, output=reports / "studies" / "tg_failures")
    runs = plan_runs(study, threads=1)
    unstable = fake_run(runs[0], n_times=3)
    unstable.attrs.update(status="unstable", failure=json.dumps({"reason": "density outside [0.5, 1.5] rho0"}))
    write_dataset(unstable, run_path(study, runs[0]))
    task = {"case": "taylor-green", "options": runs[1].options, "name": runs[1].name}
    write_dataset(error_dataset(task, "RuntimeError: synthetic failure"), run_path(study, runs[1]))
    write_dataset(combine_study(study, runs), study.output / "combined.nc")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    reports = root / "reports"
    synthetic_study(reports)
    synthetic_failures(reports)
    synthetic_consistency(reports)
    synthetic_bench_and_stability(reports)
    thresholds = root / "thresholds.toml"
    thresholds.write_text(textwrap.dedent(THRESHOLDS))
    html_path, pdf_path = build_report(reports, thresholds, strict=True)
    return reports, thresholds, html_path, pdf_path


def pdf_pages(path) -> int:
    return len(re.findall(rb"/Type\s*/Page(?![a-zA-Z])", path.read_bytes()))


def test_html_is_self_contained_with_embedded_figures(built):
    reports, _, html_path, _ = built
    assert html_path == reports / "index.html" and html_path.is_file()
    text = html_path.read_text()
    assert 'src="http' not in text and 'href="http' not in text
    assert not re.search(r'(src|href)="(?!data:|#)', text), "every src/href is embedded data or an anchor"
    assert "<link" not in text and "<script" not in text
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    # convergence, energy, Taylor-Green decay, work-precision, particles, consistency, bench, stability PNG
    assert len(images) >= 8
    import base64

    assert all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images)
    assert "could not render" not in text


def test_pdf_has_title_page_and_content_pages(built):
    _, _, _, pdf_path = built
    assert pdf_path.is_file() and pdf_path.read_bytes()[:5] == b"%PDF-"
    assert pdf_pages(pdf_path) >= 10  # title + per-study text and figure pages + the other sections


def test_study_content_is_in_the_report(built):
    _, _, html_path, _ = built
    text = html_path.read_text()
    assert "Study tg_synthetic (taylor-green)" in text
    for item in ("tg_synthetic: convergence", "tg_synthetic: energy budget", "tg_synthetic: Taylor-Green decay",
                 "tg_synthetic: work-precision", "tg_synthetic: particles"):
        assert f'alt="{item}' in text, item
    # the fitted order of the synthetic C / resolution^2 data, per h/dx line
    fitted = text[text.index('id="study-tg-synthetic'):]
    fitted = fitted[fitted.index("Fitted orders"):]
    assert fitted.count("<td>2</td>") >= 2
    # the run table: every run with its status
    section = text[text.index('id="study-tg-synthetic'):]
    runs = section[section.index('<p class="table-title">Runs</p>'):]
    runs = runs[:runs.index("</table>")]
    assert runs.count("<td>ok</td>") == 6
    # operator consistency claims (escaped '|' kept), stability table, benchmark
    # the synthetic consistency dataset lacks the study's variables: said, not invented
    assert "claims not computable from consistency.nc" in text
    assert "Largest stable CFL number: taylor-green" in text and "0.800" in text
    assert "Benchmark solver_bench.nc" in text
    front = text[text.index("Pareto front (non-dominated runs)"):]
    front = front[:front.index("</table>")]
    assert front.count("<tr>") == 1 + 3  # header and the three runs flagged on_front


def test_failed_runs_are_reported_not_plotted_as_results(built):
    _, _, html_path, _ = built
    text = html_path.read_text()
    section = text[text.index("Study tg_failures"):text.index('id="ci-thresholds"')]
    assert "No ok run: no convergence plot." in section
    assert "RuntimeError: synthetic failure" in section and "density outside [0.5, 1.5] rho0" in section
    runs = section[section.index('<p class="table-title">Runs</p>'):]
    assert runs.count('<tr class="fail">') == 2
    # the unstable run's series up to its failure are still shown (energy budget, decay)
    assert 'alt="tg_failures: energy budget' in section and "status unstable" in section


def test_threshold_table_lists_every_threshold(built):
    _, thresholds, html_path, _ = built
    text = html_path.read_text()
    section = text[text.index('id="ci-thresholds"'):]
    table = section[section.index("<table>"):section.index("</table>")]
    rows = re.findall(r"<tr(?: class=\"(\w+)\")?><td>(\d+)</td>", table)
    listed = {int(n) for _, n in rows}
    assert listed == {t.index for t in load_thresholds(thresholds)}
    by_index = {}
    for cls, n in rows:
        by_index.setdefault(int(n), set()).add(cls)
    assert by_index[1] == {"pass"}      # velocity error of the finest h/dx 2 run
    assert by_index[2] == {"fail"}      # impossible pressure bound, every h/dx 1.5 run
    # observed order 2 on both lines of tg_synthetic; the unstable and failed runs of tg_failures
    # match too (no where) and fail
    assert by_index[3] == {"pass", "fail"}
    order_rows = re.findall(r'<tr class="(\w+)"><td>3</td>(?:<td>[^<]*</td>){4}<td>([\w_]+)</td>', table)
    assert sorted(set(order_rows)) == [("fail", "tg_failures"), ("pass", "tg_synthetic")]
    assert by_index[4] == {"warn"}      # no hydrostatic run: NO MATCH
    assert "NO MATCH" in table and "synthetic: no hydrostatic run in the reports" in table


def test_empty_reports_folder_gives_a_report_with_notes(tmp_path, capsys):
    reports = tmp_path / "reports"
    reports.mkdir()
    assert cli_main(["--reports", str(reports), "--out-html", str(tmp_path / "r.html"),
                     "--out-pdf", str(tmp_path / "r.pdf")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"html": str(tmp_path / "r.html"), "pdf": str(tmp_path / "r.pdf")}
    text = (tmp_path / "r.html").read_text()
    assert "no study folder" in text and "CI thresholds" in text
    assert pdf_pages(tmp_path / "r.pdf") >= 2


def test_verdict_table_comes_first_with_computed_rows(built):
    _, _, html_path, pdf_path = built
    text = html_path.read_text()
    assert text.index('id="verdicts"') < text.index('id="study-')
    page = text[text.index('id="verdicts"'):text.index('id="about-this-report"')]
    # grouped by claim, counts per group at the top; every threshold is a regression guard row
    assert "Regression guards:" in page.split("<table>")[0]
    rows = re.findall(r'<tr( class="(\w+)")?>(.*?)</tr>', page)
    by_threshold = {}
    for _, cls, cells in rows:
        m = re.search(r"threshold #(\d)", cells)
        if m:
            by_threshold.setdefault(m.group(1), set()).add(cls or "none")
    # the theory threshold #2 fails on every h/dx 1.5 run; the order threshold #3 passes on the
    # synthetic study (order 2) and fails on the failed runs; #4 has no run: not run here (no
    # status, not counted)
    assert by_threshold["2"] == {"fail"}
    assert by_threshold["3"] == {"pass", "fail"}
    assert by_threshold["4"] == {"none"}
    assert "not run here" in page
    # each FAIL gets one line of what the source says beside what was measured
    assert page.count("/ measured:") == sum(cls == "fail" for _, cls, _ in rows)


def test_report_fits_the_study_metric_with_the_study_claim():
    # The report's fit of the study's own metric uses the same settings as `sphverify
    # convergence` and the verdict page (asymptotic range, minimum order): it once read only
    # `fit_range`, so a study declaring asymptotic_range got a detected range in the report.
    from pathlib import Path

    from sphverify.convergence import fit_options
    from sphverify.report.data import StudyData, fit_settings

    settings = {"metric": "discretisation_error_l1", "expected_order": 2.0, "asymptotic_range": [25, 200],
                "min_order": 1.5}
    study = StudyData(name="s", path=Path("."), combined=None, case="taylor-green", axes=["resolution"], fixed={},
                      settings=settings, description="")
    got = fit_settings(study, "discretisation_error_l1")
    assert got == {**fit_options(settings), "expected_order": 2.0}
    assert got["fit_range"] == [25, 200] and got["min_order"] == 1.5
    other = fit_settings(study, "velocity_error_l1")
    # the study's asymptotic range holds for every metric it shows (a detected range dropped the
    # finest point of a metric whose last step looked saturated: a 2-point fit on a 3-point study);
    # another metric's fit is a diagnostic: no expected order, so no verdict the page-1 rows lack
    # (its claim, if any, is a case expectation row computed by sphverify.verdicts)
    assert other["fit_range"] == [25, 200] and other["expected_order"] is None
    assert "min_order" not in other  # the claim's tolerances stay with the claim's metric


def _pdf_texts(pdf_path):
    from pypdf import PdfReader

    reader = PdfReader(str(pdf_path))
    return reader, [page.extract_text() or "" for page in reader.pages]


def test_pdf_text_is_whole_relative_and_bookmarked(built):
    """Read back from the PDF as a reader's tool sees it (pypdf's text extraction): no text cut
    with an ellipsis, no absolute path of this machine, simplified units, one bookmark per
    section (matplotlib writes none; sphverify.report.add_bookmarks adds them)."""
    reports, _, html_path, pdf_path = built
    reader, texts = _pdf_texts(pdf_path)
    text = "\n".join(texts) + html_path.read_text()
    assert "..." not in text and "\u2026" not in text
    root = str(reports.resolve().parent)
    assert root not in text, "an absolute path of the reports folder is in the report"
    assert "per unit depth per unit depth" not in text and "L (U/L)" not in text
    titles = [item.title for item in reader.outline if not isinstance(item, list)]
    assert titles[0] == "Verdicts" and any(t.startswith("Study ") for t in titles)
    assert "CI thresholds" in titles and "Operator consistency" in titles
    # every bookmark points at the page whose footer names its section
    for item in reader.outline:
        if not isinstance(item, list):
            page = reader.get_destination_page_number(item)
            assert item.title in texts[page], (item.title, page)


def test_pdf_table_cells_stay_in_their_columns():
    """A table with a long reason, a long unbreakable token and long header words: every cell's
    text, measured by the renderer, ends inside its column; nothing is dropped."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from sphverify.report.layout import ReportWriter, Table

    pages = []

    class Collect:
        def savefig(self, fig):
            pages.append(fig)

    w = ReportWriter(Collect(), "t")
    w.heading("Section", 1)
    reason = "the error does not fall between the two finest resolutions " * 6
    token = "taylor-green__hdx-1.5__resolution-24__shifting-delta-plus__viscosity-morris"
    rows = [[k, reason, token, "PASS", "x" * 3] for k in range(3)]
    w.table(Table(["#", "reason", "run file", "verdict", "thresholdsexpectationsheader"], rows))
    w.finish()
    texts = []
    for fig in pages:
        renderer = FigureCanvasAgg(fig).get_renderer()
        for t in fig.texts:
            texts.append((fig, t, t.get_window_extent(renderer)))
    columns = w.last_table_columns  # (left, right) in figure pixels of the table's columns
    drawn = "".join(t.get_text().replace("\n", "") for _, t, _ in texts)
    assert reason.replace(" ", "") in "".join(drawn.split()) or reason.split()[0] in drawn
    assert token.replace(" ", "") in "".join(drawn.split())  # broken over lines, not cut
    checked = 0
    for fig, t, box in texts:
        gid = t.get_gid() or ""
        if gid.startswith("table-cell-"):  # the cells (their column in the id), not headings or footers
            left, right = columns[int(gid.rsplit("-", 1)[1])]
            assert left - 0.5 <= box.x0 and box.x1 <= right + 0.5, (t.get_text()[:40], box.x0, box.x1, left, right)
            checked += 1
    assert checked >= 15
    # no header broken inside a word
    header = [t.get_text() for _, t, _ in texts if "thresholds" in t.get_text()]
    assert header and all("thresholdsexpectationsheader" in h for h in header)


def test_series_styles_fixed_per_label_and_two_point_fits_have_no_order():
    from sphverify.report.style import order_text, reset_styles, series_style

    reset_styles()
    a = series_style("shifting = none")
    b = series_style("shifting=delta-plus")
    assert series_style("shifting=none") == a and a != b  # the same label, the same style, on any panel
    # 14 operators apart, in solid lines (their own group: the first 14 styles)
    styles = [series_style(f"op{k}", group="operator") for k in range(14)]
    assert len({s["color"] for s in styles}) == 14 and {s["ls"] for s in styles} == {"-"}
    assert order_text(5.3, 2, "INCONCLUSIVE") == "2 points, no order"
    assert order_text(1.96, 3, "PASS") == "p = 1.96 (PASS)"


def test_step_progress_estimates_the_time_left():
    import io

    from sphverify.progress import StepProgress

    now = [0.0]
    out = io.StringIO()
    p = StepProgress("report", {"a": 1.0, "b": 3.0}, stream=out, clock=lambda: now[0])
    now[0] = 10.0
    line = p.step_done("a")
    # 10 s for weight 1: weight 3 left takes about 30 s
    assert "about 30 s left" in line and line in out.getvalue()
    now[0] = 40.0
    assert p.step_done("b").endswith("40 s so far")


def test_run_progress_off_a_terminal_is_a_line_every_interval():
    # under make the stream is no terminal: no bar redrawn with "\\r", but a plain line at most every
    # plain_interval seconds with the time left (elapsed / fraction done - elapsed)
    import io

    from sphverify.progress import ProgressBar

    now = [0.0]
    out = io.StringIO()  # isatty() is False
    bar = ProgressBar("taylor-green", stream=out, plain_interval=15.0, clock=lambda: now[0])
    now[0] = 5.0
    bar(10, 100, 0.1)  # too soon after the start: nothing
    now[0] = 20.0
    bar(40, 100, 0.4)
    now[0] = 25.0
    bar(50, 100, 0.5)  # 5 s after the last line: nothing
    now[0] = 40.0
    bar(100, 100, 1.0)  # done: the command prints its result
    assert out.getvalue() == "taylor-green: 40 % (t = 0.4), 20 s so far, about 30 s left\n"
