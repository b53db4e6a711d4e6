"""Thread policy (solver.threads), its use by sweeps, and the sweep's per-run progress lines."""
import io
import re

import numba
import numpy as np
import pytest
import xarray as xr

import solver.threads as T
from sphverify.progress import SweepProgress


def test_small_runs_take_one_thread():
    assert T.threads_for(T.SERIAL_BELOW_PARTICLES - 1, cores=64, max_threads=64) == 1
    assert T.threads_for(10, jobs=1, cores=2, max_threads=2) == 1


def test_jobs_times_threads_never_exceeds_the_cores():
    for cores in (1, 2, 3, 4, 8, 16):
        for jobs in range(1, cores + 1):
            t = T.threads_for(10**6, jobs=jobs, cores=cores, measure_load=False, max_threads=cores)
            assert 1 <= t and jobs * t <= max(cores, jobs)
    assert T.threads_for(10**6, jobs=2, cores=8, measure_load=False, max_threads=8) == 4
    assert T.threads_for(10**6, jobs=1, cores=8, measure_load=False, max_threads=2) == 2  # Numba's pool


def test_a_core_busy_with_other_work_is_not_used(monkeypatch):
    monkeypatch.setattr(T, "_load_of_others", lambda: 0.0)
    monkeypatch.setattr(T, "busy_cores_of_others", lambda: 1.0)
    assert T.threads_for(10**5, cores=2, max_threads=2) == 1
    assert T.threads_for(10**5, cores=4, max_threads=4) == 3
    monkeypatch.setattr(T, "busy_cores_of_others", lambda: 0.1)
    assert T.threads_for(10**5, cores=2, max_threads=2) == 2


def test_load_sample_is_sane():
    T._last_sample = None
    busy = T.busy_cores_of_others()
    assert 0.0 <= busy <= (T.os.cpu_count() or 1) + 0.5


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs a pool of 2 threads")
def test_thread_count_does_not_change_the_numbers():
    # the reason a policy may choose threads freely: 1024 particles, delta-SPH diffusion and
    # shifting (every threaded loop), 1 and 2 threads, equal bit for bit
    from sphverify.cases import load_case
    from sphverify.config import RunConfig
    from sphverify.runner import run_case

    case = load_case("taylor-green")
    out = []
    for threads in (1, 2):
        cfg = RunConfig.build(case, resolution=32, hdx=2.0, t_end=0.02, n_outputs=2, diffusion="antuono",
                              shifting="delta-plus", threads=threads)
        ds = run_case(case, cfg)
        assert ds.attrs["threads"] == threads
        out.append(ds)
    for name in out[0].data_vars:
        np.testing.assert_array_equal(out[0][name].values, out[1][name].values, err_msg=name)


def _study(tmp_path, text):
    from sphverify.sweep import load_study

    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_study(path, output=tmp_path / "out")


STUDY = """case = "taylor-green"
[fixed]
t_end = 0.02
n_outputs = 2
[sweep]
resolution = [16, 40]
"""


def test_sweep_threads_follow_the_policy(tmp_path, monkeypatch):
    import sphverify.sweep as S

    study = _study(tmp_path, STUDY)
    assert S.threads_per_run(study, 1, False) is None  # one job: each run's own default
    assert S.threads_per_run(study, 1, True) == 1  # Dask
    monkeypatch.setattr(S.study, "available_cores", lambda: 2)
    assert S.threads_per_run(study, 2, False) == 1
    # a bigger machine: min(policy(n), cores // jobs) per run
    monkeypatch.setattr(S.study, "available_cores", lambda: 8)
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 8)
    runs = S.plan_runs(study, S.threads_per_run(study, 2, False))
    threads = {r.point["resolution"]: r.options["threads"] for r in runs}
    assert threads == {16: 1, 40: 4}  # 256 particles: 1; 1600 particles: 8 // 2
    fixed = _study(tmp_path, STUDY.replace("[fixed]", "[fixed]\nthreads = 1"))
    assert S.threads_per_run(fixed, 2, False) is None


def _run_ds(status="ok", wall=1.25, metric=None, error=""):
    data = {"velocity_error_l1": ("time", np.array([0.5, 0.0123]))} if metric else {}
    return xr.Dataset(data, attrs={"status": status, "wall_time_s": wall, "error": error})


def test_progress_prints_one_line_per_run_and_a_count():
    out = io.StringIO()
    bar = SweepProgress("sweep tg", 2, skipped=1, metric="velocity_error_l1", stream=out)
    bar.run_done("taylor-green__resolution-32", _run_ds(metric=True))
    bar.run_done("taylor-green__resolution-64", _run_ds(status="error", error="ValueError: boom"))
    lines = out.getvalue().splitlines()
    assert lines[0] == "sweep tg: 3 runs, 1 already done, 2 to run"
    # an estimate of the time left (mean time per run so far x runs left) until the last run
    assert re.fullmatch(r"\[1/2\] taylor-green__resolution-32  ok  1\.2 s  velocity_error_l1=0\.0123  "
                        r"\(about \d+ s left\)", lines[1]), lines[1]
    assert lines[2] == "[2/2] taylor-green__resolution-64  error  1.2 s  (ValueError: boom)"
    assert lines[3].startswith("sweep tg: 2 ran (1 ok, 1 failed), 1 already done, ")


def test_progress_quiet_prints_nothing():
    out = io.StringIO()
    bar = SweepProgress("sweep tg", 1, stream=out, enabled=False)
    bar.run_done("x", _run_ds())
    assert out.getvalue() == ""


def test_sweep_cli_prints_progress_unless_quiet(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    study = tmp_path / "s.toml"
    study.write_text('case = "taylor-green"\n[fixed]\nt_end = 0.02\nn_outputs = 2\nthreads = 1\n[sweep]\nresolution = [12, 16]\n'
                     '[convergence]\nmetric = "velocity_error_l1"\nagainst = "resolution"\n')
    cmd = [sys.executable, "-m", "sphverify.cli", "sweep", str(study), "--output", str(tmp_path / "o")]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=repo)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("[")]
    assert len(lines) == 2 and all("  ok  " in ln and "velocity_error_l1=" in ln for ln in lines), r.stderr
    assert "2 ran (2 ok)" in r.stderr
    r = subprocess.run(cmd + ["--force", "--quiet"], capture_output=True, text=True, cwd=repo)
    assert r.returncode == 0 and "[1/2]" not in r.stderr, r.stderr


def test_a_loaded_machine_by_the_load_average_is_not_used(monkeypatch):
    # bursty other work: idle at the instant of the sample, the load average says otherwise
    monkeypatch.setattr(T, "busy_cores_of_others", lambda: 0.0)
    monkeypatch.setattr(T.os, "getloadavg", lambda: (3.0, 2.5, 2.0))
    assert T.threads_for(10**5, cores=2, max_threads=2) == 1
    monkeypatch.setattr(T.os, "getloadavg", lambda: (1.1, 1.0, 1.0))  # this process alone
    assert T.threads_for(10**5, cores=2, max_threads=2) == 2


def _tuned_steps(tuner, seconds_per_step_of, n_steps):
    """Drive a ThreadTuner with a synthetic machine: ``seconds_per_step_of(step, threads)``."""
    for s in range(n_steps):
        tuner.record(seconds_per_step_of(s, tuner.current))
    return tuner


def test_thread_tuner_leaves_two_threads_when_they_are_slower():
    from solver.threads import ThreadTuner

    # contended machine: two threads 2.5x slower than one (measured 1.7-3.7x, module docstring)
    t = _tuned_steps(ThreadTuner(2, 1), lambda s, k: 0.01 if k == 1 else 0.025, 4000)
    assert t.current == 1
    # the probes of the losing count back off: at most ~log2 of the epochs are spent there
    assert t.steps_at[2] < 0.03 * 4000, t.summary()


def test_thread_tuner_keeps_the_faster_count_and_follows_a_load_change():
    from solver.threads import ThreadTuner

    quiet = lambda s, k: 0.01 / (1.7 if k == 2 else 1.0)  # noqa: E731
    t = _tuned_steps(ThreadTuner(1, 2), quiet, 2000)
    assert t.current == 2 and t.steps_at[2] > 0.9 * 2000, t.summary()
    # a competing process arrives at step 2000: two threads become 3x slower than one
    loaded = lambda s, k: quiet(s, k) if s < 2000 else (0.01 if k == 1 else 0.03)  # noqa: E731
    t = _tuned_steps(ThreadTuner(1, 2), loaded, 6000)
    assert t.current == 1, t.summary()


def test_default_threads_are_tuned_and_explicit_threads_fixed():
    from sphverify.cases import load_case
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    case = load_case("taylor-green")

    def sim(resolution, threads):
        return build_simulation(case, RunConfig.build(case, resolution=resolution, threads=threads))

    assert sim(16, None).thread_tuner is None  # below the crossover: one thread, never tuned
    fixed = sim(32, 1)
    assert fixed.thread_tuner is None and fixed.threads == 1
    assert 32 * 32 >= T.SERIAL_BELOW_PARTICLES
    if min(numba.config.NUMBA_NUM_THREADS, T.available_cores()) >= 2:
        tuned = sim(32, None)
        assert tuned.thread_tuner is not None and {tuned.threads, tuned.thread_tuner.other} == {1, 2}


def test_thread_tuner_reacts_at_once_to_load_arriving_late_in_a_long_run():
    from solver.threads import ThreadTuner

    quiet = lambda s, k: 0.01 / (1.7 if k == 2 else 1.0)  # noqa: E731
    arrives = 30000  # long after the probe interval has backed off to its maximum
    loaded = lambda s, k: quiet(s, k) if s < arrives else (0.01 if k == 1 else 0.03)  # noqa: E731
    t = ThreadTuner(2, 1)
    switched_at = None
    for s in range(arrives + 2000):
        t.record(loaded(s, t.current))
        if s >= arrives and t.current == 1 and switched_at is None:
            switched_at = s
    # one slow epoch (about 0.25 s of steps) triggers the probe: a few epochs, not 128
    assert switched_at is not None and switched_at - arrives < 100, (switched_at, t.summary())


def test_idle_openmp_workers_sleep_rather_than_spin():
    # Numba's OpenMP layer (libgomp) spins idle workers after every parallel region unless told
    # otherwise; on cores busy with other work that spinning is CPU taken from them. The solver
    # asks for passive waiting before the layer loads, and a user's own choice is kept.
    import os
    import subprocess
    import sys

    code = "import solver, os; print(os.environ['OMP_WAIT_POLICY'], os.environ['KMP_BLOCKTIME'])"
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "KMP_BLOCKTIME")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["PASSIVE", "0"]
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[0] == "ACTIVE"
