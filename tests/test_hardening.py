"""Faults beyond bad option values: errors by meaning at the top of the CLI, interruptions,
outputs checked before work, cost estimates, checkpoints on the command line, sweep workers
that die with their parent, stale temporaries, corrupt caches. Most tests run no solver; the
few that do use tiny runs (resolution 8-16, a few steps)."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sphverify import cli
from sphverify.io import OutputError, check_output, write_dataset

REPO = Path(__file__).resolve().parent.parent
SPHV = [sys.executable, "-m", "sphverify.cli"]


def _main_with(monkeypatch, capsys, fn):
    """``main`` running ``fn`` as a command; this file counts as sphverify's own code (else an
    error raised here would be reported as one in a user's case file)."""
    monkeypatch.setattr(cli, "SPHVERIFY_PACKAGES", (*cli.SPHVERIFY_PACKAGES, REPO / "tests"))
    monkeypatch.setitem(cli.COMMANDS, "boom", fn)
    code = cli.main(["boom"])
    return code, capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# errors by meaning


def test_internal_error_keeps_the_traceback_and_asks_for_a_report(monkeypatch, capsys):
    def fn(argv):
        return {}["missing"]

    code, err = _main_with(monkeypatch, capsys, fn)
    assert code == cli.EXIT_INTERNAL
    assert "Traceback" in err and "KeyError" in err and "please report" in err


def test_value_error_inside_a_library_is_a_bug_not_bad_input(monkeypatch, capsys):
    code, err = _main_with(monkeypatch, capsys, lambda argv: np.zeros(2).reshape(3))
    assert code == cli.EXIT_INTERNAL and "Traceback" in err


def test_ctrl_c_exits_130_and_says_what_was_kept(monkeypatch, capsys):
    from sphverify.progress import note_kept

    def fn(argv):
        note_kept("3 of 5 runs finished and written", key="sweep")
        raise KeyboardInterrupt

    code, err = _main_with(monkeypatch, capsys, fn)
    assert code == cli.EXIT_INTERRUPTED
    assert "interrupted" in err and "3 of 5 runs finished" in err and "Traceback" not in err


def test_sigterm_is_handled_like_ctrl_c(monkeypatch, capsys):
    def fn(argv):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        return 0

    code, err = _main_with(monkeypatch, capsys, fn)
    assert code == cli.EXIT_TERMINATED and "terminated" in err


def test_os_error_is_one_line_naming_the_file(monkeypatch, capsys):
    def fn(argv):
        open("/nonexistent-folder/x.txt")

    code, err = _main_with(monkeypatch, capsys, fn)
    assert code == 2 and "/nonexistent-folder/x.txt" in err and len(err.strip().splitlines()) == 1


def test_closed_output_pipe_ends_quietly():
    """`sphverify cases | head -0`: the reader is gone before the output is written."""
    p = subprocess.Popen([*SPHV, "cases"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == cli.EXIT_BROKEN_PIPE
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_error_in_a_case_metric_names_the_file_and_line(tmp_path):
    from tests.test_bad_input import _case_source

    src = _case_source(extra="    def metrics(self, sim, t, config):\n        return {'m': 1 / 0}\n")
    case = tmp_path / "bad_metric.py"
    case.write_text(src)
    line = src.splitlines().index("        return {'m': 1 / 0}") + 1
    r = subprocess.run([*SPHV, "run", str(case), "--resolution", "8", "--n-outputs", "1", "--out", str(tmp_path / "o.nc")],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2, r.stderr
    assert f"bad_metric.py, line {line}: ZeroDivisionError" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_nan_metric_is_marked_in_the_status_and_the_series_kept(tmp_path):
    from tests.test_bad_input import _case_source

    src = _case_source(extra="    def metrics(self, sim, t, config):\n        return {'m': float('nan')}\n")
    (tmp_path / "nan_metric.py").write_text(src)
    out = tmp_path / "o.nc"
    r = subprocess.run([*SPHV, "run", str(tmp_path / "nan_metric.py"), "--resolution", "8", "--n-outputs", "1",
                        "--out", str(out)], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == cli.EXIT_RUN_FAILED, r.stderr
    assert "metric(s) m are NaN" in r.stderr
    ds = xr.open_dataset(out)
    assert ds.attrs["status"] == "nan-metric" and ds.attrs["non_finite_metrics"] == "m"
    assert ds["kinetic_energy"].size == 2  # the series is kept


# --------------------------------------------------------------------------------------------
# outputs


def test_free_space_is_checked_before_work(tmp_path, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(OutputError, match="MB free in"):
        check_output(tmp_path / "x.nc", "--out", estimate_bytes=10**6)


def test_full_disk_while_writing_is_one_error_naming_the_file(tmp_path, monkeypatch):
    def fail(self, path, *a, **k):
        Path(path).write_bytes(b"partial")
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", fail)
    with pytest.raises(OutputError, match=r"cannot write .*x\.nc.*NetCDF: HDF error.*MB free"):
        write_dataset(xr.Dataset({"a": ("t", [1.0])}), tmp_path / "x.nc")
    assert list(tmp_path.iterdir()) == []  # no temporary left


def test_stale_temporaries_of_dead_writers_are_removed(tmp_path):
    target = tmp_path / "x.nc"
    dead = tmp_path / ".x.nc.999999999.abcd.tmp"  # pid above any pid_max
    legacy = tmp_path / ".x.nc.k2j3h4.tmp"  # a writer that did not record its pid
    live = tmp_path / f".x.nc.{os.getppid()}.abcd.tmp"  # a live concurrent writer
    for p in (dead, legacy, live):
        p.write_bytes(b"half")
    write_dataset(xr.Dataset({"a": ("t", [1.0])}), target)
    assert target.is_file() and not dead.exists() and not legacy.exists() and live.exists()


def test_existing_artefact_is_regenerated_but_a_dataset_needs_overwrite(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()
    fig.savefig(tmp_path / "f.png")
    plt.close(fig)
    check_output(tmp_path / "f.png", "--figure", (".png",), replace_own=True)  # ours: replaced
    (tmp_path / "g.png").write_bytes(b"\x89PNG not matplotlib")
    with pytest.raises(OutputError, match="not written by sphverify"):
        check_output(tmp_path / "g.png", "--figure", (".png",), replace_own=True)
    write_dataset(xr.Dataset({"a": ("t", [1.0])}), tmp_path / "d.nc")
    with pytest.raises(OutputError, match="pass --overwrite"):
        check_output(tmp_path / "d.nc", "--out")
    check_output(tmp_path / "d.nc", "--out", overwrite=True)


def test_sweep_refuses_a_folder_of_another_study(tmp_path):
    out = tmp_path / "out"
    write_dataset(xr.Dataset({"a": ("t", [1.0])}, attrs={"study": "someone_else"}), out / "combined.nc")
    args = [*SPHV, "sweep", "studies/taylor_green_quick.toml", "--dry-run", "--output", str(out)]
    r = subprocess.run(args, capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and "holds the results of study 'someone_else'" in r.stderr, r.stderr
    r = subprocess.run([*args, "--overwrite"], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr


# --------------------------------------------------------------------------------------------
# cost estimates


@pytest.mark.parametrize("case_name", ["taylor-green", "oscillating-drop", "hydrostatic", "standing-wave"])
def test_cost_estimate_matches_the_solver(case_name):
    """The estimate's particles and time step are the solver's (probe at resolution 16,
    scaled): particles within 2 %, dt within 1 %."""
    from sphverify.cases import load_case
    from sphverify.config import RunConfig, estimate_cost

    case = load_case(case_name)
    config = RunConfig.build(case, resolution=24)
    setup = case.setup(config)
    cost = estimate_cost(case, config)
    assert abs(cost.particles - setup.particles.n) <= 0.02 * setup.particles.n
    from sphverify.runner import build_simulation

    sim = build_simulation(case, config)
    assert cost.dt == pytest.approx(sim.stable_dt(), rel=0.01)


def test_allow_large_overrides_the_limits():
    from sphverify.cases import load_case
    from sphverify.config import ConfigError, RunConfig, check_cost

    case = load_case("taylor-green")
    config = RunConfig.build(case, resolution=4000)
    with pytest.raises(ConfigError, match="--allow-large"):
        check_cost(case, config)
    assert check_cost(case, config, allow_large=True).particles == 16_000_000


# --------------------------------------------------------------------------------------------
# checkpoints on the command line


def test_run_checkpoint_and_resume_reproduce_the_run(tmp_path, capsys):
    # in-process (the console script's function): four process starts cost ~15 s otherwise
    base = ["run", "taylor-green", "--resolution", "16", "--t-end", "0.03", "--n-outputs", "3", "--quiet"]
    ck = tmp_path / "c.npz"
    assert cli.main([*base, "--out", str(tmp_path / "a.nc"), "--checkpoint", str(ck)]) == 0, capsys.readouterr().err
    assert ck.is_file() and json.loads((tmp_path / "c.npz.config.json").read_text())["resolution"] == 16
    assert cli.main([*base, "--out", str(tmp_path / "b.nc"), "--checkpoint", str(ck), "--resume"]) == 0, \
        capsys.readouterr().err
    a, b = xr.open_dataset(tmp_path / "a.nc"), xr.open_dataset(tmp_path / "b.nc")
    np.testing.assert_array_equal(a["kinetic_energy"].values, b["kinetic_energy"].values)
    capsys.readouterr()
    code = cli.main([*base, "--resolution", "20", "--out", str(tmp_path / "c.nc"), "--checkpoint", str(ck), "--resume"])
    err = capsys.readouterr().err
    assert code == 2 and "different configuration (differs in resolution)" in err, err
    a.close()
    assert cli.main([*base, "--out", str(tmp_path / "a.nc"), "--overwrite"]) == 0  # replaced when asked


# --------------------------------------------------------------------------------------------
# sweep processes


def _slow_study(tmp_path):
    study = tmp_path / "slow.toml"
    # two runs that end at once and one that runs for minutes (killed by the test): 425,000
    # RK4 steps of 256 particles (t_end 200 ended in ~20 s once the neighbour upkeep got cheaper);
    # without the weakly-compressible reference, whose 4e6 steps to t = 2000 the cost check refuses
    study.write_text('case = "taylor-green"\nname = "slow"\n[fixed]\nresolution = 16\nn_outputs = 2\n'
                     'reference = "none"\n'
                     '[sweep]\nt_end = [0.02, 0.03, 2000.0]\n')
    return study


def _children(pid):
    import psutil

    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _start_sweep(tmp_path):
    out = tmp_path / "out"
    # SIGINT at its default in the sweep: a test suite started in the background of a
    # non-interactive shell (`make test &`) inherits it ignored, as POSIX shells do for
    # background jobs, and the sweep would rightly keep ignoring it
    p = subprocess.Popen([*SPHV, "sweep", str(_slow_study(tmp_path)), "--jobs", "2", "--output", str(out),
                          "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "runs").glob("*.nc"))) < 2:
        time.sleep(0.2)
    assert len(list((out / "runs").glob("*.nc"))) == 2, p.stderr.read() if p.poll() is not None else "timeout"
    return p, out


def _wait_gone(procs, seconds=10):
    import psutil

    gone, alive = psutil.wait_procs(procs, timeout=seconds)
    return alive


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])  # SIGTERM: as SIGINT (test above)
def test_sweep_workers_die_with_the_parent_and_finished_runs_are_kept(tmp_path, sig):
    p, out = _start_sweep(tmp_path)
    workers = [c for c in _children(p.pid) if "python" in c.name().lower()]
    assert workers
    p.send_signal(sig)
    code = p.wait(timeout=60)
    try:
        assert not _wait_gone(workers), "a sweep worker outlived its parent"
    finally:
        for w in workers:
            with __import__("contextlib").suppress(Exception):
                w.kill()
    assert len(list((out / "runs").glob("*.nc"))) == 2  # the finished runs are kept
    if sig != signal.SIGKILL:
        err = p.stderr.read()
        assert code == (143 if sig == signal.SIGTERM else 130), err
        assert "2 of 3 runs finished and written" in err, err


# --------------------------------------------------------------------------------------------
# corrupt Numba cache


def test_corrupt_numba_cache_entry_is_recompiled(tmp_path):
    (tmp_path / "cached_mod.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    code = "import solver, cached_mod; print(cached_mod.f(1))"
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{REPO}"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.stdout.strip() == "2", r.stderr
    index = next((tmp_path / "__pycache__").glob("cached_mod.f-*.nbi"))
    index.write_bytes(index.read_bytes()[:20])  # truncated, as by a kill mid-write
    for _ in range(2):  # the first run repairs the cache, the second uses it
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
        assert r.returncode == 0 and r.stdout.strip() == "2", r.stderr
    assert "Traceback" not in r.stderr
