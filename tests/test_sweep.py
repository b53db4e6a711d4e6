"""Study sweeps: validation before any run, file names, the combined dataset, resuming after
failures and SIGKILL, and local processes vs a Dask cluster giving the same numbers."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sphverify.config import ConfigError
from sphverify.io import read_dataset, write_dataset
from sphverify.sweep import (
    available_cores,
    combine_study,
    format_value,
    load_study,
    output_lock,
    plan_runs,
    run_file_name,
    run_path,
    run_study,
)
from tests.conftest import write_held_case

REPO = Path(__file__).resolve().parent.parent
# tiny runs (256-400 particles, 10-20 steps): the sweep machinery is under test, not the solver
TINY = """
case = "taylor-green"
[fixed]
scheme = "5"
background_pressure = 1.0
t_end = 0.02
n_outputs = 2
threads = 1
"""


def write_study(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def tiny_study(tmp_path, sweep='resolution = [16, 20]', extra="", out="out"):
    path = write_study(tmp_path, TINY + extra + "\n[sweep]\n" + sweep + "\n")
    return load_study(path, output=tmp_path / out)


def test_minimal_study_of_the_issue_plans_the_product(tmp_path):
    path = write_study(tmp_path, """
        case = "taylor-green"
        [fixed]
        scheme = "5"
        background_pressure = 1.0
        [sweep]
        resolution = [16, 32, 64]
        hdx = [1.5, 2.0]
        """, name="minimal.toml")
    study = load_study(path)
    assert study.name == "minimal" and study.axes == ("hdx", "resolution")
    assert study.output == Path("reports/studies/minimal")
    runs = plan_runs(study)
    assert len(runs) == 6
    assert runs[0].name == "taylor-green__hdx-1.5__resolution-16"
    assert {r.config.resolved()["background_pressure"] for r in runs} == {1.0}


@pytest.mark.parametrize("text, message", [
    ('case = "taylor-green"\nsweeep = 1\n[sweep]\nhdx = [1.5]', "sweeep"),
    ('case = "taylor-green"\n[fixed]\nhdxx = 1.5\n[sweep]\nresolution = [16]', "hdxx"),
    ('case = "taylor-green"\n[sweep]\nresolution = [16, "many"]', r"\[sweep\] resolution\[1\]"),
    ('case = "taylor-green"\n[sweep]\nresolution = 16', "resolution: expected a non-empty list"),
    ('case = "taylor-green"\n[fixed]\nscheme = "9"\n[sweep]\nresolution = [16]', "scheme"),
    ('case = "taylor-green"\n[fixed]\nhdx = 1.5\n[sweep]\nhdx = [1.5, 2.0]', "hdx both fixed and swept"),
    ('case = "taylor-green"\n[fixed]\nhdx = 1.5', "nothing to sweep"),
    ('case = "no-such-case"\n[sweep]\nhdx = [1.5]', "no-such-case"),
    ('[sweep]\nhdx = [1.5]', "case: required"),
    ('case = "taylor-green"\n[sweep]\nhdx = [1.5]\nresolution = [16]\n[[combination]]\nhdx = 2.0',
     r"combination\]\] #1: sets hdx"),
    ('case = "taylor-green"\n[sweep]\nhdx = [1.5]\n[convergence]\nmetric = "velocity_error_l1"', "against"),
    ('case = "taylor-green"\n[sweep]\nresolution = [16]\n[convergence]\nmetric = "e"\nfit_range = [32, 16]', "fit_range"),
    ('case = "taylor-green"\n[sweep]\nresolution = [16]\n[convergence]\nmetric = "e"\nslope = 2', "slope"),
    ('case = "taylor-green"\nname = "a/b"\n[sweep]\nresolution = [16]', "name"),
])
def test_bad_study_files_are_refused_naming_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_study(write_study(tmp_path, text))


def test_combination_rules_are_checked_per_run_before_any_run(tmp_path):
    """hdx 0.8 passes the option's range but is below Wendland C2's minimum: the RunConfig of
    that run fails when the study is planned, naming the run and the option."""
    study = tiny_study(tmp_path, sweep="resolution = [16]\nhdx = [1.5, 0.8]")
    with pytest.raises(ConfigError, match=r"run hdx=0.8, resolution=16: --hdx"):
        plan_runs(study)
    with pytest.raises(ConfigError, match="--hdx"):
        run_study(study, progress=False)
    assert not (tmp_path / "out" / "runs").exists() or not list((tmp_path / "out" / "runs").iterdir())


def test_value_formatting_and_run_names_are_stable():
    assert [format_value(v) for v in (1.5, 2.0, 32, "5", "4bis", 1e-5)] == ["1.5", "2.0", "32", "5", "4bis", "1e-05"]
    assert run_file_name("taylor-green", {"resolution": 32, "hdx": 1.5}) == "taylor-green__hdx-1.5__resolution-32"


def test_combinations_add_points_to_the_product(tmp_path):
    study = tiny_study(tmp_path, sweep='resolution = [16, 20]\nhdx = [1.5]',
                       extra="")
    text = (tmp_path / "study.toml").read_text() + '\n[[combination]]\nresolution = 24\nhdx = 2.0\n' \
        '[[combination]]\nresolution = 16\nhdx = 1.5\n'  # the second is already in the product
    study = load_study(write_study(tmp_path, text, "combo.toml"), output=tmp_path / "combo")
    assert study.points == [{"hdx": 1.5, "resolution": 16}, {"hdx": 1.5, "resolution": 20},
                            {"hdx": 2.0, "resolution": 24}]


def test_sweep_writes_runs_and_combined_and_skips_finished_runs(tmp_path):
    study = tiny_study(tmp_path, sweep="resolution = [16, 20]\nhdx = [1.5, 2.0]\n"
                                       "[[combination]]\nresolution = 24\nhdx = 1.5")
    result = run_study(study, progress=False)
    assert sorted(result.ran) == sorted(r.name for r in plan_runs(study)) and not result.failed
    ds = read_dataset(tmp_path / "out" / "combined.nc")
    assert dict(ds.sizes) == {"hdx": 2, "resolution": 3, "time": 3}
    assert ds.status.sel(hdx=2.0, resolution=24).item() == "not_in_study"
    assert np.isnan(ds.final_velocity_error_l1.sel(hdx=2.0, resolution=24))
    run = read_dataset(tmp_path / "out" / "runs" / "taylor-green__hdx-2.0__resolution-20.nc")
    cell = ds.sel(hdx=2.0, resolution=20)
    assert cell.final_velocity_error_l1.item() == run.velocity_error_l1.values[-1]
    np.testing.assert_array_equal(cell.kinetic_energy.values, run.kinetic_energy.values)  # same output times
    assert cell.energy_residual_max.item() == np.abs(run.energy_balance_residual.values).max()
    assert cell.n_particles.item() == 400 and cell.decay_rate.item() == run.decay_rate.item()
    assert json.loads(cell.config.item())["hdx"] == 2.0
    np.testing.assert_allclose(ds.time.values, [0.0, 0.01, 0.02])  # one t_end: physical time
    np.testing.assert_allclose(ds.time_normalised.values, [0.0, 0.5, 1.0])
    assert ds.time.attrs["units"] == "L/U"

    mtimes = {p: p.stat().st_mtime_ns for p in (tmp_path / "out" / "runs").glob("*.nc")}
    again = run_study(study, progress=False)
    assert again.ran == [] and len(again.skipped) == 5
    assert mtimes == {p: p.stat().st_mtime_ns for p in (tmp_path / "out" / "runs").glob("*.nc")}


def test_changed_fixed_options_rerun_instead_of_reusing_stale_files(tmp_path):
    run_study(tiny_study(tmp_path), progress=False)
    changed = tiny_study(tmp_path, extra="seed = 3\nperturbation = 0.01\n")
    result = run_study(changed, progress=False)
    assert len(result.ran) == 2 and result.skipped == []


def test_failed_runs_are_recorded_and_rerun(tmp_path):
    """A run raising at run time is caught in the worker: status "error" with the message in
    its file and in the combined dataset; the next sweep reruns only that run."""
    (tmp_path / "broken_case.py").write_text(textwrap.dedent("""
        from sphverify.cases.taylor_green import TaylorGreen

        class Broken(TaylorGreen):
            name = "broken-tg"

            def metrics(self, sim, t, config):
                if config.re > 1000 and t > 0:
                    raise RuntimeError(f"boom at re {config.re:g}")
                return super().metrics(sim, t, config)

        CASE = Broken()
        """))
    text = TINY.replace('"taylor-green"', '"broken_case.py"') + "\n[sweep]\nre = [100.0, 2000.0]\nresolution = [16]\n"
    study = load_study(write_study(tmp_path, text), output=tmp_path / "out")
    result = run_study(study, progress=False)
    assert result.failed == ["broken-tg__re-2000.0__resolution-16"]
    ds = read_dataset(tmp_path / "out" / "combined.nc")
    assert ds.status.sel(re=2000.0).item() == "error"
    assert "RuntimeError: boom at re 2000" in ds.error.sel(re=2000.0).item()
    assert ds.status.sel(re=100.0).item() == "ok" and np.isfinite(ds.final_velocity_error_l1.sel(re=100.0)).all()
    ok_file = tmp_path / "out" / "runs" / "broken-tg__re-100.0__resolution-16.nc"
    mtime = ok_file.stat().st_mtime_ns
    again = run_study(study, progress=False)
    assert again.ran == ["broken-tg__re-2000.0__resolution-16"] and ok_file.stat().st_mtime_ns == mtime


def test_unstable_and_missing_runs_in_the_combined_dataset(tmp_path):
    """An unstable run keeps its series up to the failure (NaN after it on the normalised
    grid) and its diagnosis; a run without a file is "missing". Run files are synthetic."""
    study = tiny_study(tmp_path, sweep="resolution = [16, 20, 24]")
    runs = plan_runs(study)
    times = np.array([0.0, 0.01, 0.02])
    for run, n, status in ((runs[0], 3, "ok"), (runs[1], 2, "unstable")):
        ds = xr.Dataset({"kinetic_energy": ("time", np.arange(n, dtype=float))}, coords={"time": times[:n]},
                        attrs={"status": status, "failure": '{"code": "density"}' if status != "ok" else "{}",
                               "config": json.dumps(run.config.resolved())})
        write_dataset(ds, run_path(study, run))
    combined = combine_study(study, runs)
    assert list(combined.status.values) == ["ok", "unstable", "missing"]
    np.testing.assert_array_equal(combined.kinetic_energy.sel(resolution=20).values, [0.0, 1.0, np.nan])
    assert combined.final_kinetic_energy.sel(resolution=20).item() == 1.0
    assert "density" in combined.error.sel(resolution=20).item()


def test_time_series_of_different_t_end_share_the_normalised_grid(tmp_path):
    text = TINY.replace("t_end = 0.02\n", "") + "\n[sweep]\nt_end = [0.02, 0.04]\nresolution = [16]\n"
    study = load_study(write_study(tmp_path, text), output=tmp_path / "out")
    ds = run_study(study, progress=False).combined
    np.testing.assert_allclose(ds.time.values, [0.0, 0.5, 1.0])
    assert ds.time.attrs["units"] == "1" and "normalised" in ds.time.attrs["long_name"]
    np.testing.assert_allclose(ds.t_end.values, [0.02, 0.04])
    assert (ds.max_speed.isel(time=-1) == ds.final_max_speed).all()


def test_a_second_sweep_into_the_same_folder_is_refused(tmp_path):
    study = tiny_study(tmp_path)
    with output_lock(study.output):
        with pytest.raises(ConfigError, match="another sweep"):
            run_study(study, progress=False)


def test_jobs_beyond_the_cores_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="--jobs"):
        run_study(tiny_study(tmp_path), jobs=available_cores() + 1, progress=False)


NUMBERS_THAT_VARY = ("wall_time_s", "run_time_s")  # timing; everything else is deterministic


def assert_same_numbers(a: xr.Dataset, b: xr.Dataset):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        if name in NUMBERS_THAT_VARY:
            continue
        if a[name].dtype.kind == "f":
            np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
        elif name != "config" and name != "run_file":
            assert (a[name].values == b[name].values).all(), name


def test_local_processes_and_dask_cluster_give_the_same_numbers(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    study = tiny_study(tmp_path, sweep="resolution = [16, 20]", out="local")
    local = run_study(study, jobs=min(2, available_cores()), progress=False)
    assert len(local.ran) == 2
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        on_dask = run_study(tiny_study(tmp_path, sweep="resolution = [16, 20]", out="dask"),
                            scheduler=cluster.scheduler_address, progress=False)
    assert len(on_dask.ran) == 2 and not on_dask.failed
    assert_same_numbers(local.combined, on_dask.combined)
    assert (local.combined.status == "ok").all()


def sweep_command(study, out):
    code = "import sys; from sphverify.sweep import cli_main; sys.exit(cli_main(sys.argv[1:]))"
    return [sys.executable, "-c", code, str(study), "--output", str(out), "--quiet"]


def test_killed_sweep_resumes_without_redoing_finished_runs(tmp_path):
    """SIGKILL while the third run is held in progress (its case's metrics wait for a file the
    test creates only after the kill: deterministic on any machine); every visible run file must
    be complete; the rerun keeps them and finishes the rest."""
    release = write_held_case(tmp_path, "config.resolution > 38")
    path = write_study(tmp_path, TINY.replace('"taylor-green"', '"held_case.py"')
                       + "\n[sweep]\nresolution = [16, 36, 40]\n")
    out = tmp_path / "out"
    runs_dir = out / "runs"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(sweep_command(path, out), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    try:
        while len(list(runs_dir.glob("*.nc"))) < 2:  # the two free runs done; the third is held
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no two run files after 120 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    finished = sorted(runs_dir.glob("*.nc"))
    assert len(finished) == 2, "the held run finished before the kill"
    for f in finished:  # nothing half-written under a run name
        assert read_dataset(f).attrs["status"] == "ok"
    mtimes = {f.name: f.stat().st_mtime_ns for f in finished}
    release.touch()  # the resumed sweep's held run goes through

    resumed = subprocess.run(sweep_command(path, out), env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads(resumed.stdout.splitlines()[0])
    assert summary["skipped"] == len(finished) and summary["ran"] == 3 - len(finished), resumed.stderr
    assert {f.name: f.stat().st_mtime_ns for f in finished} == mtimes
    assert len(list(runs_dir.glob("*.nc"))) == 3 and not list(runs_dir.glob(".*.tmp"))
    assert (read_dataset(out / "combined.nc").status == "ok").all()
