"""One verdict per claim everywhere: the verdict objects built from the datasets
(``sphverify.verdicts.all_rows``) are what page 1 shows, what the study page's fit table
shows, what ``sphverify convergence`` prints and what ``sphverify check`` prints. Built on a
synthetic study folder (exact orders known; no runs, no Numba)."""
from __future__ import annotations

import html
import json
import numpy as np
import pytest
import xarray as xr

from sphverify.cases import load_case
from sphverify.check import cli_main as check_main
from sphverify.check import load_thresholds
from sphverify.claims import CLAIMS
from sphverify.config import RunConfig
from sphverify.convergence import cli_main as convergence_main
from sphverify.convergence import convergence_table
from sphverify.io import write_dataset
from sphverify.report.sections import threshold_rows
from sphverify.verdicts import NOT_RUN, all_rows, group_counts

CASE = load_case("taylor-green")
RES = [16, 24, 32, 48]


def _study(tmp_path):
    """reports/studies/tg: fixed h/dx 2 (4 h^2 + 0.05: O(h^2) then a floor) and h ~ dx^0.75 (exact dx^1.5),
    the decay-rate ratio 1 + 5 h (O(h), above the claim's 0.05 accuracy floor) on both; a thresholds file of two guards, one of which
    matches no run (not run here)."""
    law = {"coefficient": 2.0, "exponent": 0.25, "reference": 16.0}
    points = [(2.0, r) for r in RES] + [(round(2.0 * (r / 16) ** 0.25, 4), r) for r in RES[1:]]
    hdx = sorted({h for h, _ in points})
    shape = (len(hdx), len(RES))
    err = np.full(shape, np.nan)
    ratio = np.full(shape, np.nan)
    status = np.full(shape, "not_in_study", dtype=object)
    config = np.full(shape, "{}", dtype=object)
    for h, r in points:
        i, j = hdx.index(h), RES.index(r)
        hh = h / r
        err[i, j] = 4.0 * hh**2 + (0.05 if h == 2.0 else 0.0)
        ratio[i, j] = 1.0 + 5.0 * hh
        status[i, j] = "ok"
        config[i, j] = json.dumps(RunConfig.build(CASE, resolution=r, hdx=h, t_end=1.0).resolved(), sort_keys=True)
    settings = {"metric": "velocity_error_l1", "against": "resolution", "claim": "tg.path-order",
                "paths": [{"name": "h ~ dx^0.75", "where": {}, "hdx_law": law, "claim": "tg.path-order"},
                          {"name": "h/dx 2", "where": {"hdx": 2.0}, "claim": "tg.fixed-hdx-floor"}]}
    ds = xr.Dataset({"final_velocity_error_l1": (("hdx", "resolution"), err),
                     "decay_rate_ratio": (("hdx", "resolution"), ratio),
                     "run_time_s": (("hdx", "resolution"), np.where(np.isfinite(err), 1.0, np.nan)),
                     "status": (("hdx", "resolution"), status),
                     "error": (("hdx", "resolution"), np.full(shape, "", dtype=object)),
                     "config": (("hdx", "resolution"), config)},
                    coords={"hdx": hdx, "resolution": RES},
                    attrs={"study": "tg", "case": "taylor-green", "axes": '["hdx", "resolution"]',
                           "convergence": json.dumps(settings),
                           "metric_kinds": json.dumps({"velocity_error_l1": "error", "decay_rate_ratio": "ratio"})})
    folder = tmp_path / "reports" / "studies" / "tg"
    (folder / "runs").mkdir(parents=True)
    write_dataset(ds, folder / "combined.nc")
    th = tmp_path / "t.toml"
    th.write_text('[[threshold]]\ncase = "taylor-green"\nmetric = "velocity_error_l1"\nmax = 0.2\n'
                  'origin = "regression"\nclaim = "ci.taylor-green"\nwhere = { hdx = 2.0 }\n'
                  '[[threshold]]\ncase = "taylor-green"\nmetric = "velocity_error_l1"\nmax = 1.0\n'
                  'origin = "regression"\nclaim = "ci.taylor-green"\nwhere = { resolution = 128 }\n')
    return folder, th


@pytest.fixture()
def verdicts(tmp_path):
    folder, th = _study(tmp_path)
    by_file = {th: threshold_rows(load_thresholds(th), [folder])}
    return folder, th, all_rows([folder], by_file, None)


def test_every_row_names_a_registered_claim_and_its_source(verdicts):
    _, _, rows = verdicts
    assert rows
    for r in rows:
        assert r.claim_id in CLAIMS, r.claim
        assert CLAIMS[r.claim_id].source in r.source
        assert r.group in ("lecture", "toolkit", "regression")


def test_the_claims_hold_on_exact_data(verdicts):
    _, _, rows = verdicts
    by = {(r.claim_id, r.key.split(":")[-1]): r for r in rows}
    assert by[("tg.path-order", "h ~ dx^0.75")].verdict == "PASS"  # exact dx^1.5
    assert by[("tg.fixed-hdx-floor", "h/dx 2")].verdict == "PASS"  # 4 h^2 + 0.05 stalls (finest local order 0.35)
    assert "stalls" in by[("tg.fixed-hdx-floor", "h/dx 2")].observed
    # the expectation on the decay-rate ratio: |ratio - 1| = 5 h falls at order 1 at fixed h/dx
    # (>= its minimum 1: PASS) and 0.75 along the path (FAIL: below 1)
    exp = {r.key.split(":")[-1]: r for r in rows if r.claim_id == "tg.decay-rate"}
    assert exp["h/dx 2"].verdict == "PASS" and exp["h ~ dx^0.75"].verdict == "FAIL"
    counts = group_counts(rows)
    assert counts["regression"][NOT_RUN] == 1  # the unmatched threshold: listed, not counted
    assert sum(counts["regression"][v] for v in ("PASS", "FAIL", "INCONCLUSIVE")) == 4  # 4 runs at h/dx 2


def test_page_one_shows_every_verdict_once_with_guards_under_their_claim(verdicts, tmp_path):
    from matplotlib.backends.backend_pdf import PdfPages

    from sphverify.report.layout import ReportWriter
    from sphverify.report.sections import verdict_section

    _, _, rows = verdicts
    with PdfPages(tmp_path / "p.pdf") as pdf:
        w = ReportWriter(pdf, "t")
        verdict_section(w, rows)
        w.finish()
    page = "".join(w.html)
    table_rows = page.split("<tr")
    for r in rows:
        mine = [t for t in table_rows if f"<td>{html.escape(r.claim)}</td><td>{html.escape(r.expected)}</td>"
                f"<td>{html.escape(r.observed)}</td>" in t]
        # once as its own row (a guard is listed a second time under the claim it guards, when that
        # claim has a row here: ci.taylor-green has none, so once)
        assert len(mine) == 1, r.claim
        assert f"<td>{r.verdict}</td>" in mine[0]
    assert "Regression guards: 4 PASS, 0 FAIL, 0 INCONCLUSIVE (1 not run here, not counted)" in page


def test_study_page_and_sphverify_convergence_print_the_same_verdicts(verdicts, capsys):
    from sphverify.report.data import fit_settings, load_study_data

    folder, _, rows = verdicts
    study = load_study_data(folder)
    table = convergence_table(study.combined, "velocity_error_l1", "resolution",
                              **fit_settings(study, "velocity_error_l1")).set_index("path")
    assert convergence_main([str(folder)]) == 0
    printed = capsys.readouterr().out.splitlines()
    for r in rows:
        if not r.key.startswith("convergence:"):
            continue
        path = r.key.split(":")[-1]
        assert table.loc[path, "verdict"] == r.verdict  # the study page's fit table
        line = next(line for line in printed if line.strip().startswith(path))
        assert r.verdict in line  # sphverify convergence


def test_sphverify_check_prints_the_guard_verdicts(verdicts, capsys):
    folder, th, rows = verdicts
    check_main([str(folder), "--thresholds", str(th), "--allow-unmatched"])
    out = capsys.readouterr().out
    guards = [r for r in rows if r.key.startswith("threshold:")]
    assert sum(r.verdict == "PASS" for r in guards) == out.count(" PASS")
    assert sum(r.verdict == NOT_RUN for r in guards) == out.count("SKIP")
    assert sum(r.verdict == "FAIL" for r in guards) == out.count(" FAIL")
