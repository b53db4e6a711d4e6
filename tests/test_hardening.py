"""Faults beyond bad option values: errors by meaning at the top of the CLI, interruptions,
outputs checked before work, files the toolkit did not write (ownership by provenance, per
command and file type), hand-edited, damaged or stale datasets (integrity records), cost
estimates, checkpoints on the command line, sweep workers that die with their parent, stale
temporaries, corrupt caches, module entry points (bench, bench_goals, peer) checking before they
work. Most tests run no solver; the few that do use tiny runs (resolution 8-20, a few steps)."""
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
from tests.conftest import write_held_case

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

    from sphverify.io import atomic_savefig

    fig = plt.figure()
    atomic_savefig(fig, tmp_path / "f.png")  # sphverify's figure: marked in its PNG text chunk
    fig.savefig(tmp_path / "mine.png")  # the same figure saved by the user's own matplotlib call
    plt.close(fig)
    check_output(tmp_path / "f.png", "--figure", (".png",), replace_own=True)  # ours: replaced
    for foreign in ("mine.png", "g.png"):
        if foreign == "g.png":
            (tmp_path / "g.png").write_bytes(b"\x89PNG not matplotlib")
        with pytest.raises(OutputError, match="not written by sphverify"):
            check_output(tmp_path / foreign, "--figure", (".png",), replace_own=True)
        check_output(tmp_path / foreign, "--figure", (".png",), replace_own=True, overwrite=True)  # on request
    write_dataset(xr.Dataset({"a": ("t", [1.0])}), tmp_path / "d.nc")
    with pytest.raises(OutputError, match="pass --overwrite"):
        check_output(tmp_path / "d.nc", "--out")
    check_output(tmp_path / "d.nc", "--out", overwrite=True)


# --------------------------------------------------------------------------------------------
# ownership by provenance (sphverify.ownership), per file type and per writing command


def _foreign_files(folder):
    """Files a user made that look like sphverify's by content but carry no provenance mark:
    a netCDF dataset (xarray's own writer), an HTML page mentioning sphverify, a matplotlib PNG
    and PDF, a markdown table that starts like the claims table, a CSV like convergence.csv."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xr.Dataset({"velocity_error_l1": ("t", [0.1, 0.2])}, attrs={"note": "my sphverify notes"}).to_netcdf(
        folder / "notes.nc")
    (folder / "notes.html").write_text("<html><head><title>sphverify notes</title></head><body>my notes on sphverify"
                                       "</body></html>\n")
    fig = plt.figure()
    fig.savefig(folder / "thesis.png")
    fig.savefig(folder / "thesis.pdf")
    plt.close(fig)
    (folder / "notes.md").write_text("| claim | my verdict |\n|---|---|\n| sphverify | fine |\n")
    (folder / "convergence.csv").write_text("resolution,order\n16,2.0\n")
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def test_ownership_is_decided_by_provenance_not_content(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphverify.io import atomic_savefig, atomic_write
    from sphverify.ownership import is_ours, sidecar_path

    _foreign_files(tmp_path)
    assert not any(is_ours(p) for p in tmp_path.iterdir())
    ours = tmp_path / "ours"
    ours.mkdir()
    write_dataset(xr.Dataset({"a": ("t", [1.0])}), ours / "d.nc")
    fig = plt.figure()
    atomic_savefig(fig, ours / "f.png")
    atomic_savefig(fig, ours / "f.pdf")
    plt.close(fig)
    atomic_write(ours / "t.md", "| claim | x |\n", record=True)
    atomic_write(ours / "r.html", '<html><head><meta name="generator" content="sphverify 0"></head></html>',
                 record=True)
    atomic_write(ours / "plain.html", "<html>sphverify</html>", record=True)  # a record but no generator meta
    assert [p.name for p in sorted(ours.iterdir()) if not p.name.startswith(".") and is_ours(p)] == \
        ["d.nc", "f.pdf", "f.png", "r.html", "t.md"]
    # edited by hand after sphverify wrote it: the user's now
    (ours / "t.md").write_text("| claim | x |\nmy edit\n")
    assert not is_ours(ours / "t.md") and sidecar_path(ours / "t.md").is_file()
    # a sidecar copied beside another file of the same name does not transfer ownership
    (ours / "r.html").write_text("<html><head><meta name=\"generator\" content=\"sphverify 0\"></head>mine</html>")
    assert not is_ours(ours / "r.html")


_TINY_STUDY = 'case = "taylor-green"\nname = "tiny"\n[fixed]\nt_end = 0.01\nn_outputs = 1\n[sweep]\nresolution = [16]\n'
# (command, argv with F for the foreign file and TMP/ for the test folder, the foreign file)
WRITERS = [
    ("run", ["run", "taylor-green", "--resolution", "16", "--out", "F"], "notes.nc"),
    ("run snapshots", ["run", "taylor-green", "--resolution", "16", "--snapshots", "2", "--out", "TMP/run.nc"],
     "run_001.vtu"),
    ("report html", ["report", "--reports", "TMP/", "--out-html", "F"], "notes.html"),
    ("report pdf", ["report", "--reports", "TMP/", "--out-pdf", "F"], "thesis.pdf"),
    ("consistency table", ["consistency", "--quick", "--out", "TMP/c.nc", "--table", "F"], "notes.md"),
    ("consistency dataset", ["consistency", "--quick", "--out", "F"], "notes.nc"),
    ("stability figure", ["stability", "--out", "TMP/s.nc", "--figure", "F"], "thesis.png"),
    ("stability dataset", ["stability", "--out", "F"], "notes.nc"),
    ("workprecision figure", ["workprecision", "--out", "TMP/w.nc", "--figure", "F"], "thesis.png"),
    ("workprecision dataset", ["workprecision", "--out", "F"], "notes.nc"),
    ("workprecision physics cost", ["workprecision", "--physics-cost", "F"], "notes.nc"),
    ("sweep combined", ["sweep", "TMP/tiny.toml", "--dry-run", "--output", "TMP/study"], "study/combined.nc"),
    ("sweep run file", ["sweep", "TMP/tiny.toml", "--dry-run", "--output", "TMP/study"],
     "study/runs/taylor-green__resolution-16.nc"),
    ("sweep convergence table", ["sweep", "TMP/tiny.toml", "--dry-run", "--output", "TMP/study"],
     "study/convergence.csv"),
    ("bench", ["sphverify.bench.throughput", "--threads", "1", "--out", "F"], "notes.nc"),
    ("bench crossover", ["sphverify.bench.throughput", "--threads", "1", "--crossover", "F"], "notes.nc"),
    ("bench_goals", ["sphverify.bench.goals", "--out", "F", "--resolution", "16", "--thread-resolution", "16"],
     "notes.nc"),
    ("peer", ["sphverify.bench.peer", "--out", "F", "--skip-warm"], "notes.nc"),
]


@pytest.mark.parametrize("what,argv,foreign", WRITERS, ids=[w[0] for w in WRITERS])
def test_every_writer_refuses_a_foreign_file_before_work(tmp_path, monkeypatch, capsys, what, argv, foreign):
    """A file of the type the command writes, made by the user (``_foreign_files``), is refused
    in one line, exit 2, before any work; the file is untouched and nothing is added."""
    import importlib

    made = _foreign_files(tmp_path)
    target = tmp_path / foreign
    if foreign.endswith(".vtu"):  # the user's own ParaView file where a snapshot would go
        target.write_text("<VTKFile>mine</VTKFile>\n")
    if foreign.startswith("study/"):  # the sweep's folder holds only this one foreign file
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(made["convergence.csv" if foreign.endswith(".csv") else "notes.nc"])
    (tmp_path / "tiny.toml").write_text(_TINY_STUDY)
    before = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    args = [str(target) if a == "F" else str(tmp_path / a[4:]) if a.startswith("TMP/") else a for a in argv]
    monkeypatch.chdir(REPO)
    capsys.readouterr()
    if args[0].startswith("sphverify."):
        module = importlib.import_module(args[0])
        code = module.main(args[1:]) if args[0] == "sphverify.bench.peer" else cli.guarded_main(module.main, args[1:])
    else:
        code = cli.main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "not written by sphverify" in err, err
    after = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before  # untouched, and nothing written beside it


def test_overwrite_replaces_a_foreign_file_on_request(tmp_path):
    from sphverify.ownership import check_replace, is_ours

    _foreign_files(tmp_path)
    with pytest.raises(OutputError, match="pass --overwrite"):
        check_replace(tmp_path / "notes.md", "--table", overwrite=False, dataset=False)
    check_replace(tmp_path / "notes.md", "--table", overwrite=True, dataset=False)
    from sphverify.io import atomic_write

    atomic_write(tmp_path / "notes.md", "| claim |\n", record=True)
    assert is_ours(tmp_path / "notes.md")  # now sphverify's: regenerated without --overwrite next time
    check_replace(tmp_path / "notes.md", "--table", overwrite=False, dataset=False)


def test_report_html_and_pdf_carry_the_ownership_mark(tmp_path):
    from sphverify.ownership import is_ours
    from sphverify.report import build_report

    html_path, pdf_path = build_report(tmp_path, thresholds=None)
    assert is_ours(html_path) and is_ours(pdf_path)


def test_long_output_name_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    """245 characters fit the 255-byte name limit, their temporary name (+22) does not."""
    name = "x" * 242 + ".nc"
    monkeypatch.chdir(REPO)
    code = cli.main(["run", "taylor-green", "--resolution", "16", "--out", str(tmp_path / name)])
    err = capsys.readouterr().err
    assert code == 2 and "the file name is 245 bytes; at most 233" in err, err
    assert not list(tmp_path.iterdir())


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
    from sphverify.config import RunConfig
    from sphverify.cost import estimate_cost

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
    from sphverify.config import ConfigError, RunConfig
    from sphverify.cost import check_cost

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


def _held_study(tmp_path):
    """Two runs that end at once and one held until the test releases it: its case's metrics
    wait, from the first output after t = 0, for a file the test creates (deterministic: the
    held run is running whenever the test signals the sweep, however fast the machine)."""
    release = write_held_case(tmp_path, "config.t_end > 0.035")
    study = tmp_path / "held.toml"
    study.write_text('case = "held_case.py"\nname = "held"\n[fixed]\nresolution = 16\nn_outputs = 2\n'
                     'reference = "none"\n'
                     '[sweep]\nt_end = [0.02, 0.03, 0.04]\n')
    return study, release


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
    study, release = _held_study(tmp_path)
    p = subprocess.Popen([*SPHV, "sweep", str(study), "--jobs", "2", "--output", str(out),
                          "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "runs").glob("*.nc"))) < 2:
        time.sleep(0.2)
    assert len(list((out / "runs").glob("*.nc"))) == 2, p.stderr.read() if p.poll() is not None else "timeout"
    return p, out, release


def _wait_gone(procs, seconds=10):
    import psutil

    gone, alive = psutil.wait_procs(procs, timeout=seconds)
    return alive


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])  # SIGTERM: as SIGINT (test above)
def test_sweep_workers_die_with_the_parent_and_finished_runs_are_kept(tmp_path, sig):
    p, out, release = _start_sweep(tmp_path)
    workers = [c for c in _children(p.pid) if "python" in c.name().lower()]
    assert workers
    p.send_signal(sig)
    code = p.wait(timeout=60)
    try:
        assert not _wait_gone(workers), "a sweep worker outlived its parent"
    finally:
        release.touch()  # a held run that survived would end now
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


# --------------------------------------------------------------------------------------------
# integrity of what is read back (sphverify.integrity)


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """A real two-run study (Taylor-Green at resolution 16, two steps): its folder."""
    folder = tmp_path_factory.mktemp("tiny")
    toml = folder / "tiny.toml"
    toml.write_text('case = "taylor-green"\nname = "tiny"\n[fixed]\nt_end = 0.01\nn_outputs = 1\nthreads = 1\n'
                    'reference = "none"\n[sweep]\nresolution = [16, 20]\n')
    r = subprocess.run([*SPHV, "sweep", str(toml), "--output", str(folder / "out"), "--quiet"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    return folder / "out"


def _copy_study(src, dst):
    import shutil

    shutil.copytree(src, dst, copy_function=shutil.copy2)  # modification times kept
    return dst


def _refused(monkeypatch, capsys, argv, fragment):
    monkeypatch.chdir(REPO)
    capsys.readouterr()
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and fragment in err, err
    return err


def _report_folder(tmp_path, study):
    reports = tmp_path / "reports"
    _copy_study(study, reports / "studies" / "tiny")
    return reports


def test_hand_edited_combined_value_is_refused_by_every_reader(tiny_study, tmp_path, monkeypatch, capsys):
    """final_velocity_error_l1 lowered by hand (as in a FAIL made PASS) with xarray, which keeps
    every attribute: check, convergence and report (the verdicts) refuse, naming the file."""
    out = _copy_study(tiny_study, tmp_path / "out")
    combined = out / "combined.nc"
    ds = xr.load_dataset(combined)
    assert float(ds["final_velocity_error_l1"].min()) > 0  # halving it changes every value
    ds["final_velocity_error_l1"][...] = 0.5 * ds["final_velocity_error_l1"]
    ds.to_netcdf(tmp_path / "edited.nc")
    os.replace(tmp_path / "edited.nc", combined)
    for argv in (["check", str(out)], ["check", str(combined)], ["convergence", str(out), "--metric",
                                                                   "velocity_error_l1"]):
        _refused(monkeypatch, capsys, argv, "its data no longer match the hash")
    reports = _report_folder(tmp_path, out)
    _refused(monkeypatch, capsys, ["report", "--reports", str(reports)], "its data no longer match the hash")
    assert not (reports / "index.html").exists()


def test_combined_whose_run_file_changed_is_refused(tiny_study, tmp_path, monkeypatch, capsys):
    out = _copy_study(tiny_study, tmp_path / "out")
    run = sorted((out / "runs").glob("*.nc"))[0]
    ds = xr.load_dataset(run)
    ds["velocity_error_l1"][...] = 0.5
    write_dataset(ds, run)  # a valid dataset of its own, no longer the one combined
    for argv in (["check", str(out)], ["convergence", str(out / "combined.nc"), "--metric", "velocity_error_l1"]):
        _refused(monkeypatch, capsys, argv, f"run file runs/{run.name} changed after the combination")
    run.unlink()
    _refused(monkeypatch, capsys, ["check", str(out)], f"run file runs/{run.name} it was built from is missing")


def test_stale_and_truncated_combined_are_refused(tiny_study, tmp_path, monkeypatch, capsys):
    out = _copy_study(tiny_study, tmp_path / "out")
    extra = out / "runs" / "taylor-green__resolution-24.nc"  # a run the combination does not know
    write_dataset(xr.load_dataset(sorted((out / "runs").glob("*.nc"))[0]), extra)
    os.utime(extra, (time.time() + 10, time.time() + 10))
    for argv in (["check", str(out)], ["convergence", str(out), "--metric", "velocity_error_l1"]):
        _refused(monkeypatch, capsys, argv, "(stale)")
    _refused(monkeypatch, capsys, ["report", "--reports", str(_report_folder(tmp_path, out))], "(stale)")
    extra.unlink()
    combined = out / "combined.nc"
    combined.write_bytes(combined.read_bytes()[: combined.stat().st_size // 2])
    for argv in (["check", str(out)], ["convergence", str(out), "--metric", "velocity_error_l1"]):
        _refused(monkeypatch, capsys, argv, "is not a readable netCDF file")


def test_truncated_consistency_dataset_fails_the_report(tiny_study, tmp_path, monkeypatch, capsys):
    """Not a report of "0 claims" with exit 0: one line naming the file, exit 2."""
    reports = _report_folder(tmp_path, tiny_study)
    cons = reports / "consistency" / "consistency.nc"
    cons.parent.mkdir(parents=True)
    write_dataset(xr.Dataset({"a": ("x", np.arange(1000.0))}), cons)
    cons.write_bytes(cons.read_bytes()[:300])
    _refused(monkeypatch, capsys, ["report", "--reports", str(reports)], "consistency.nc' is not a readable netCDF")


def test_intact_study_is_read(tiny_study, monkeypatch, capsys):
    """The control of the tests above: the same folder untouched is checked (exit 0 or 1, the
    thresholds' verdict; not 2) and its data hash is the one recorded."""
    from sphverify.integrity import DATA_HASH_ATTR, data_hash, read_combined

    ds = read_combined(tiny_study / "combined.nc")
    assert ds.attrs[DATA_HASH_ATTR] == data_hash(ds)
    monkeypatch.chdir(REPO)
    assert cli.main(["check", str(tiny_study)]) in (0, 1)


# --------------------------------------------------------------------------------------------
# every tool checks before it works (module entry points, cost, cache, sweep planning)


@pytest.mark.parametrize("argv,fragment", [
    (["--out", ""], "--out: an empty path"),
    (["--out", "/proc/goals.nc"], "--out: cannot write in '/proc'"),
    (["--out", "TMP/adir.nc"], "is a directory"),
    (["--res", "16"], "unrecognized arguments: --res 16"),  # no abbreviation of --resolution
    (["--resolution", "4000"], "--resolution: 4000 is out of range [16, 400]"),
])
def test_bench_goals_checks_its_options_before_the_benchmark(tmp_path, capsys, argv, fragment):
    from sphverify.bench import goals as bench_goals

    (tmp_path / "adir.nc").mkdir()
    argv = [str(tmp_path / a[4:]) if a.startswith("TMP/") else a for a in argv]
    code = cli.guarded_main(bench_goals.main, argv)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and fragment in err, err


@pytest.mark.parametrize("argv,fragment", [
    (["--ours", "--resolution 4000"], "above the limit of 4,000,000 particles"),
    (["--ours", "--mach 1e-7"], "above the limit of 1,000,000 steps"),
    (["--ours", "--scheme 3 --diffusion antuono"], "--diffusion: antuono is defined for schemes 2 and 5"),
    (["--ours", "--bogus 1"], "unrecognized arguments: --bogus"),
    # PySPH's own step: 0.25 h / (c0 + U) = 1.4e-4 at nx 400, 1.76e6 steps to t = 100
    (["--nx", "400", "30", "--t-end", "100"], "PySPH's run would take about 1,760,000 steps"),
])
def test_peer_checks_our_and_its_runs_before_installing(tmp_path, capsys, argv, fragment):
    from sphverify.bench import peer

    venv = tmp_path / "venv"
    code = peer.main([*argv, "--peer-venv", str(venv), "--work", str(tmp_path / "work"),
                      "--out", str(tmp_path / "peer.nc")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and fragment in err, err
    assert not venv.exists() and not (tmp_path / "work").exists()  # nothing installed, nothing run


def test_unwritable_cache_folder_is_one_line_before_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SPHVERIFY_CACHE_DIR", "/proc/sphverify-cache")
    monkeypatch.chdir(REPO)
    code = cli.main(["run", "taylor-green", "--resolution", "16", "--t-end", "0.01", "--out", str(tmp_path / "r.nc")])
    err = capsys.readouterr().err
    assert code == 2 and "SPHVERIFY_CACHE_DIR" in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


def test_failed_cache_write_leaves_no_empty_temporary(tmp_path, monkeypatch):
    """A full disk while the solver writes a generated module: an OSError naming the folder,
    and no 0-byte temporary file left in the cache."""
    from solver import specialise

    monkeypatch.setattr(specialise, "cache_dir", lambda: tmp_path)
    monkeypatch.setattr(specialise, "_loaded", {})
    real_fdopen = os.fdopen

    class Full:
        def __init__(self, fd):
            self.f = real_fdopen(fd, "w")

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

        def write(self, text):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fdopen", lambda fd, mode="r": Full(fd))
    with pytest.raises(OSError, match="cannot write the solver's generated code"):
        specialise.specialise("solver.rhs_template", {})  # no bindings: a valid, never-cached module
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob("_sphv_*"))


def test_sweep_caps_its_default_output_count_as_run_does(tmp_path, monkeypatch, capsys):
    """t_end 0.01 at resolution 16 is 2 steps: the default 50 outputs become 2 (as in `run`),
    not a refusal of the study's own default."""
    from sphverify.sweep import load_study, plan_runs

    toml = tmp_path / "s.toml"
    toml.write_text('case = "taylor-green"\n[fixed]\nt_end = 0.01\n[sweep]\nresolution = [16]\n')
    monkeypatch.chdir(REPO)
    assert cli.main(["sweep", str(toml), "--dry-run", "--output", str(tmp_path / "o")]) == 0, capsys.readouterr().err
    (run,) = plan_runs(load_study(toml, output=tmp_path / "o"))
    assert run.config.n_outputs == 2


def test_study_name_of_any_script_is_accepted(tmp_path, monkeypatch, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('case = "taylor-green"\nname = "études_ß"\n[fixed]\nt_end = 0.01\nn_outputs = 1\n'
                    '[sweep]\nresolution = [16]\n')
    monkeypatch.chdir(REPO)
    assert cli.main(["sweep", str(toml), "--dry-run", "--output", str(tmp_path / "o")]) == 0, capsys.readouterr().err
    toml.write_text(toml.read_text().replace("études_ß", "../x"))
    assert cli.main(["sweep", str(toml), "--dry-run", "--output", str(tmp_path / "o")]) == 2
    assert "must be letters (of any script)" in capsys.readouterr().err


def test_unreachable_scheduler_is_refused_before_any_run(tmp_path, monkeypatch, capsys):
    toml = tmp_path / "s.toml"
    toml.write_text('case = "taylor-green"\n[fixed]\nt_end = 0.01\nn_outputs = 1\n[sweep]\nresolution = [16]\n')
    import sphverify.sweep

    monkeypatch.setattr(sphverify.sweep, "SCHEDULER_CONNECT_TIMEOUT_S", 1.0)  # nothing listens on port 9
    monkeypatch.chdir(REPO)
    code = cli.main(["sweep", str(toml), "--output", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert code == 2 and "no Dask scheduler answers at 'tcp://127.0.0.1:9'" in err, err
    assert not (tmp_path / "o" / "runs").exists()


def test_stability_of_a_viscous_drop_uses_the_model_error(tmp_path, monkeypatch, capsys):
    """The default stability study's drop with MG viscosity has no exact solution, so no
    semi_axis_error_max: it is judged by its error against the viscous model (the case's
    fallback metric, same 0.2 R bound) instead of crashing with a KeyError."""
    from sphverify.stability import CASE_SETTINGS

    assert CASE_SETTINGS["oscillating-drop"].metric_fallback == "semi_axis_model_error_max"
    monkeypatch.chdir(REPO)
    out = tmp_path / "stab.nc"
    code = cli.main(["stability", "--cases", "oscillating-drop", "--schemes", "5", "--integrators", "rk4",
                     "--viscosities", "mg", "--diffusions", "none", "--out", str(out), "--quiet"])
    assert code == 0, capsys.readouterr().err
    ds = xr.load_dataset(out)
    assert json.loads(ds.attrs["criteria"])["oscillating-drop"]["metric_fallback"] == "semi_axis_model_error_max"
    # every probe was judged (stable or with a reason), and the limit is a CFL number
    assert int(ds["n_probes"].item()) >= 1 and float(ds["max_stable_cfl"].item()) >= float(ds.attrs["cfl_min"])


def test_consistency_dataset_carries_version_and_commit(tmp_path):
    import sphverify
    from sphverify.consistency import write_study

    write_study(xr.Dataset({"a": ("x", [1.0])}), tmp_path / "c.nc")
    attrs = xr.load_dataset(tmp_path / "c.nc").attrs
    assert attrs["sphverify_version"] == sphverify.__version__ and attrs["git_commit"]


def test_a_convergence_table_from_before_the_records_beside_its_own_study_is_the_sweep_s(tmp_path, monkeypatch,
                                                                                        capsys):
    """Migration: convergence.csv without a sidecar in a folder whose combined.nc is this
    study's (written_by, same study name) was written by the sweep; beside another study's
    combined dataset, or with a sidecar that no longer matches, it is refused."""
    out = tmp_path / "study"
    (tmp_path / "tiny.toml").write_text(_TINY_STUDY)
    write_dataset(xr.Dataset({"a": ("t", [1.0])}, attrs={"study": "tiny"}), out / "combined.nc")
    (out / "convergence.csv").write_text("resolution,order\n16,2.0\n")
    monkeypatch.chdir(REPO)
    argv = ["sweep", str(tmp_path / "tiny.toml"), "--dry-run", "--output", str(out)]
    assert cli.main(argv) == 0, capsys.readouterr().err
    from sphverify.io import atomic_write

    atomic_write(out / "convergence.csv", "resolution,order\n16,2.0\n", record=True)
    (out / "convergence.csv").write_text("resolution,order\n16,1.0\n")  # edited after the sweep wrote it
    assert cli.main(argv) == 2 and "convergence.csv' exists and was not written by sphverify" in \
        capsys.readouterr().err


@pytest.mark.parametrize("argv,fragment", [
    (["--repeats", "0"], "--repeats: 0 is out of range [1, 100]"),
    (["--threads", "99999"], "--threads: 99999 is out of range [1,"),
    (["--repeat", "2"], "unrecognized arguments: --repeat 2"),
])
def test_bench_checks_its_options_before_timing(tmp_path, capsys, argv, fragment):
    from sphverify.bench import throughput as bench

    code = cli.guarded_main(bench.main, [*argv, "--out", str(tmp_path / "b.nc")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and fragment in err, err
    assert not list(tmp_path.iterdir())
