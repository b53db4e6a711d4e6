"""CI thresholds: pass, fail, no match, bad files, and the end-to-end CI check (the quick
study against the shipped reference_data/thresholds.toml)."""
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sphverify.cases import load_case
from sphverify.check import cli_main, evaluate, load_runs, load_thresholds
from sphverify.config import ConfigError, RunConfig
from sphverify.io import write_dataset

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "reference_data" / "thresholds.toml"
QUICK_STUDY = REPO / "studies" / "taylor_green_quick.toml"
CASE = load_case("taylor-green")
HDX, RES = [1.5, 2.0], [16, 32, 64]


def synthetic_combined(path, constant={1.5: 0.5, 2.0: 0.2}, status=None):
    """A combined dataset as the sweep writes it, without running anything: the error is
    ``C(hdx) / resolution^2`` (order 2 exactly), with real resolved configs."""
    shape = (len(HDX), len(RES))
    err = np.array([[constant[h] / r**2 for r in RES] for h in HDX])
    config = np.empty(shape, dtype=object)
    for i, h in enumerate(HDX):
        for j, r in enumerate(RES):
            config[i, j] = json.dumps(RunConfig.build(CASE, scheme="5", hdx=h, resolution=r, t_end=0.1,
                                                      background_pressure=1.0).resolved(), sort_keys=True)
    st = np.full(shape, "ok", dtype=object)
    for (i, j), s in (status or {}).items():
        st[i, j] = s
    ds = xr.Dataset({"final_velocity_error_l1": (("hdx", "resolution"), err),
                     "wall_time_s": (("hdx", "resolution"), np.ones(shape)),
                     "status": (("hdx", "resolution"), st),
                     "error": (("hdx", "resolution"), np.full(shape, "", dtype=object)),
                     "config": (("hdx", "resolution"), config),
                     "run_file": (("hdx", "resolution"), np.array([[f"runs/tg__hdx-{h}__resolution-{r}.nc"
                                                                    for r in RES] for h in HDX], dtype=object))},
                    coords={"hdx": HDX, "resolution": RES}, attrs={"axes": '["hdx", "resolution"]', "study": "synthetic"})
    return write_dataset(ds, path)


def thresholds_file(tmp_path, body, name="thresholds.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def run_check(capsys, *argv):
    code = cli_main([str(a) for a in argv])
    return code, capsys.readouterr().out


def test_passing_thresholds_exit_zero(tmp_path, capsys):
    data = synthetic_combined(tmp_path / "combined.nc")
    # where: scheme as an int and hdx as 2 (an int) must still match "5" and 2.0
    th = thresholds_file(tmp_path, """
        [[threshold]]
        case = "taylor-green"
        metric = "velocity_error_l1"
        origin = "regression"
        max = 1e-4
        where = { scheme = 5, hdx = 2, resolution = 64 }
        note = "value 4.9e-5"
        [[threshold]]
        case = "taylor-green"
        metric = "final_velocity_error_l1"
        origin = "regression"
        max = 0.002
        where = { hdx = 1.5 }
        """)
    code, out = run_check(capsys, data, "--thresholds", th)
    assert code == 0, out
    assert out.count("PASS") == 4 and "FAIL" not in out
    assert "+51.2%" in out  # margin (1e-4 - 4.883e-5) / 1e-4


def test_a_value_out_of_bounds_fails(tmp_path, capsys):
    data = synthetic_combined(tmp_path / "combined.nc")
    th = thresholds_file(tmp_path, """
        [[threshold]]
        case = "taylor-green"
        metric = "velocity_error_l1"
        origin = "regression"
        max = 1e-3
        where = { hdx = 1.5 }
        """)
    code, out = run_check(capsys, data, "--thresholds", th)
    assert code == 1
    # 0.5/16^2 = 2.0e-3 fails, 0.5/32^2 = 4.9e-4 and 0.5/64^2 pass
    assert out.count("FAIL") == 1 and out.count("PASS") == 2
    table = evaluate(load_thresholds(th), load_runs(data))
    assert list(table.result) == ["FAIL", "PASS", "PASS"]
    assert table.margin.iloc[0] == pytest.approx((1e-3 - 0.5 / 256) / 1e-3)


def test_a_min_bound_and_a_failed_run(tmp_path):
    data = synthetic_combined(tmp_path / "combined.nc", status={(1, 2): "unstable"})
    th = thresholds_file(tmp_path, """
        [[threshold]]
        case = "taylor-green"
        metric = "velocity_error_l1"
        origin = "regression"
        min = 1e-6
        where = { hdx = 2.0 }
        """)
    table = evaluate(load_thresholds(th), load_runs(data))
    assert list(table.result) == ["PASS", "PASS", "FAIL"]  # the unstable run fails whatever its value
    assert "unstable" in table.detail.iloc[2]


def test_a_threshold_matching_no_run_fails_unless_allowed(tmp_path, capsys):
    data = synthetic_combined(tmp_path / "combined.nc")
    th = thresholds_file(tmp_path, """
        [[threshold]]
        case = "taylor-green"
        metric = "velocity_error_l1"
        origin = "regression"
        max = 1.0
        where = { resolution = 128 }
        """)
    code, out = run_check(capsys, data, "--thresholds", th)
    assert code == 1 and "NO MATCH" in out
    # every threshold unmatched: nothing was checked, which --allow-unmatched does not make a pass
    with pytest.raises(ConfigError, match="nothing was checked"):
        run_check(capsys, data, "--thresholds", th, "--allow-unmatched")


def test_a_missing_metric_fails(tmp_path):
    data = synthetic_combined(tmp_path / "combined.nc")
    th = thresholds_file(tmp_path, '[[threshold]]\ncase = "taylor-green"\nmetric = "nonsense"\nmax = 1.0\norigin = "regression"\n')
    table = evaluate(load_thresholds(th), load_runs(data))
    assert (table.result == "FAIL").all() and "no metric 'nonsense'" in table.detail.iloc[0]


def test_observed_order_thresholds_per_line(tmp_path):
    data = synthetic_combined(tmp_path / "combined.nc")
    body = """
        [[threshold]]
        case = "taylor-green"
        metric = "velocity_error_l1"
        origin = "order"
        statistic = "observed_order"
        against = "resolution"
        min = {lo}
        max = 2.5
        """
    table = evaluate(load_thresholds(thresholds_file(tmp_path, body.format(lo=1.9))), load_runs(data))
    assert list(table.result) == ["PASS", "PASS"]  # one row per h/dx line
    np.testing.assert_allclose(table.value, [2.0, 2.0], atol=1e-9)
    table = evaluate(load_thresholds(thresholds_file(tmp_path, body.format(lo=2.1))), load_runs(data))
    assert list(table.result) == ["FAIL", "FAIL"]


@pytest.mark.parametrize("body, message", [
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmaxx = 1.0', r"threshold #1 \(taylor-green m\): unknown key\(s\) maxx"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0\norigin = "regression"\n[[threshold]]\ncase = "taylor-green"\nmetric = "m"',
     r"threshold #2 \(taylor-green m\): needs max or min"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmin = 2.0\nmax = 1.0', "min 2 must be below max 1"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = "small"', "max: expected a finite number"),
    ('[[threshold]]\ncase = "taylor-green"\nmax = 1.0', "metric: required"),
    ('[[threshold]]\nmetric = "m"\nmax = 1.0', "case: required"),
    ('[[threshold]]\ncase = "no-such-case"\nmetric = "m"\nmax = 1.0', "no-such-case"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0\nwhere = { hdxx = 1.5 }', "hdxx"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0\nwhere = { resolution = "many" }', "resolution"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0\nstatistic = "mean"', "statistic"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0', "origin: required"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0\norigin = "measured"', "origin: required"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmin = 1.0\norigin = "order"', "goes with statistic"),
    ('[[threshold]]\ncase = "taylor-green"\nmetric = "m"\nmax = 1.0\nagainst = "hdx"', "against"),
    ('[threshold]\ncase = "taylor-green"', "threshold"),
    ('thresholds = 1', "unknown key"),
    ('', "no \\[\\[threshold\\]\\] entries"),
])
def test_bad_thresholds_files_are_refused_naming_the_entry(tmp_path, body, message):
    with pytest.raises(ConfigError, match=message):
        load_thresholds(thresholds_file(tmp_path, body))


def test_shipped_thresholds_file_is_valid():
    thresholds = load_thresholds(SHIPPED)
    assert len(thresholds) >= 8 and all(t.note for t in thresholds)


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    """The quick study, run once for the tests below (~2-7 s warm)."""
    from sphverify.sweep import cli_main as sweep_main

    out = tmp_path_factory.mktemp("quick")
    assert sweep_main([str(QUICK_STUDY), "--output", str(out), "--quiet"]) == 0
    return out


def test_quick_study_passes_the_shipped_thresholds(quick_study, capsys):
    """The CI accuracy check: a regression that raises an error by 1.5x fails here."""
    code, out = run_check(capsys, quick_study, "--thresholds", SHIPPED)
    assert code == 0, out
    assert "NO MATCH" not in out and out.count("PASS") >= 10


def test_one_run_file_and_a_folder_without_combined(quick_study, capsys, tmp_path):
    run_file = quick_study / "runs" / "taylor-green__hdx-1.5__resolution-32.nc"
    code, out = run_check(capsys, run_file, "--thresholds", SHIPPED)
    assert code == 1 and "NO MATCH" in out  # the other runs' thresholds find nothing
    code, out = run_check(capsys, run_file, "--thresholds", SHIPPED, "--allow-unmatched")
    assert code == 0 and "velocity_error_l1" in out
    runs_only = tmp_path / "runs_only"
    (runs_only / "runs").mkdir(parents=True)
    for f in (quick_study / "runs").glob("*.nc"):
        (runs_only / "runs" / f.name).write_bytes(f.read_bytes())
    assert len(load_runs(runs_only)) == 6
    assert run_check(capsys, runs_only, "--thresholds", SHIPPED)[0] == 0
