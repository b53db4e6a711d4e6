"""A user case whose metrics or summary raise keeps what the run recorded and says where."""
import json

import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import run_case

CASE = '''
import numpy as np
from solver import Box, Particles
from sphverify.cases.base import Case, Setup, lattice


class Faulty(Case):
    name = "faulty-shear"
    default_t_end = 0.05  # 8 steps of 0.00625 (0.5 h / c0 at res 12): 4 outputs every 2 steps

    def setup(self, config):
        n = config.resolution
        dx = 1.0 / n
        pos = lattice(n, n, dx)
        vel = np.column_stack([np.sin(2 * np.pi * pos[:, 1]), np.zeros(len(pos))])
        return Setup(particles=Particles(pos=pos, vel=vel, rho=1.0, volume=dx * dx),
                     box=Box((0, 0), (1, 1), (True, True)), h=config.hdx * dx, dx=dx, c0=10.0)

    def metrics(self, sim, t, config):
        if t > FAIL_METRICS_AFTER:
            raise RuntimeError("metric broke")
        return {"speed": float(np.abs(sim.state.vel).max())}

    def summary(self, times, series, config):
        if FAIL_SUMMARY:
            raise KeyError("no such series")
        return {"n": float(len(times))}


FAIL_METRICS_AFTER = {after}
FAIL_SUMMARY = {summary}
CASE = Faulty()
'''


def _run(tmp_path, after, summary):
    f = tmp_path / "faulty.py"
    f.write_text(CASE.replace("{after}", str(after)).replace("{summary}", str(summary)))
    case = load_case(str(f))
    return run_case(case, RunConfig.build(case, resolution=12, n_outputs=4, threads=1)), f


def test_a_failing_summary_keeps_the_series(tmp_path):
    ds, f = _run(tmp_path, after=1e9, summary=True)
    assert ds.attrs["status"] == "error"
    failure = json.loads(ds.attrs["failure"])
    assert failure["reason"] == "case summary raised" and "KeyError" in failure["error"]
    assert failure["file"] == str(f) and failure["line"] > 0
    assert ds["speed"].size == 5 and ds["kinetic_energy"].size == 5  # every output kept


def test_a_failing_metric_keeps_the_outputs_before_it(tmp_path):
    ds, _ = _run(tmp_path, after=0.02, summary=False)
    assert ds.attrs["status"] == "error"
    failure = json.loads(ds.attrs["failure"])
    assert failure["reason"] == "case metrics raised" and "metric broke" in failure["error"]
    assert 0.02 < failure["time"] <= 0.026
    # outputs every 0.0125 (2 steps): t = 0 and 0.0125 are recorded, the metric raises at t = 0.025
    assert ds["speed"].size == 2 and list(ds["time"].values) == pytest.approx([0.0, 0.0125])


# --------------------------------------------------------------------------------------------
# values of the wrong kind, checked where the case produced them


USER_CASE = '''
import numpy as np
from solver import Box, Particles
from sphverify.cases.base import Case, Setup, lattice

CALLS = __file__ + ".setup-calls"


class User(Case):
    name = "user-shear"
    default_t_end = 0.01

    def setup(self, config):
        with open(CALLS, "a") as f:
            f.write("x")
        n = config.resolution
        dx = 1.0 / n
        pos = lattice(n, n, dx)
        vel = np.column_stack([np.sin(2 * np.pi * pos[:, 1]), np.zeros(len(pos))])
        SETUP_RESULT = Setup(particles=Particles(pos=pos, vel=vel, rho=1.0, volume=dx * dx),
                             box=Box((0, 0), (1, 1), (True, True)), h=config.hdx * dx, dx=dx, c0=10.0)
        return SETUP_RESULT

    def metrics(self, sim, t, config):
        speed = float(np.abs(sim.state.vel).max())
        print("progress of my case", end="")  # no newline: must not reach the JSON line
        if t > 0.02:
            return BAD
        return {"speed": speed}


CASE = User()
'''
# what the metrics return from the third output on (t = 0.025 of outputs every 0.0125)
BAD_METRICS = {
    "a string": ('{"speed": "fast"}', "metrics value 'speed' is a str ('fast'), expected a real number"),
    "an array": ('{"speed": np.ones(3)}', "metrics value 'speed' is an array of shape (3,)"),
    "other names": ('{"velocity": 1.0}', "metrics names changed between outputs (missing now: speed; new: velocity)"),
    "not a dict": ("[1.0]", "metrics returned a list, expected a dict"),
    "a complex number": ('{"speed": 1j}', "metrics value 'speed' is a complex"),
}


def _user_case(tmp_path, bad="{}", setup_result="SETUP_RESULT"):
    f = tmp_path / "user_case.py"
    f.write_text(USER_CASE.replace("BAD", bad).replace("return SETUP_RESULT", f"return {setup_result}"))
    return f


def _cli(argv, monkeypatch, capsys):
    from sphverify.cli import main

    monkeypatch.chdir(REPO)
    capsys.readouterr()
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


REPO = __import__("pathlib").Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("kind", list(BAD_METRICS))
def test_a_metric_of_the_wrong_kind_is_named_and_the_series_kept(tmp_path, monkeypatch, capsys, kind):
    import xarray as xr

    bad, message = BAD_METRICS[kind]
    f = _user_case(tmp_path, bad)
    out = tmp_path / "run.nc"
    code, stdout, err = _cli(["run", str(f), "--resolution", "12", "--t-end", "0.05", "--n-outputs", "4",
                              "--threads", "1", "--quiet", "--out", str(out)], monkeypatch, capsys)
    lines = err.strip().splitlines()
    assert code == 2 and message in lines[-1], err
    # the case file and the line of its metrics method (the `def metrics` line of USER_CASE)
    line = USER_CASE.splitlines().index("    def metrics(self, sim, t, config):") + 1
    assert f"user_case.py, line {line}:" in lines[-1] and "in the case's metrics" in lines[-1], lines[-1]
    ds = xr.load_dataset(out)  # the outputs before the bad one are kept: t = 0 and 0.0125
    assert ds["speed"].size == 2 and float(ds["time"][-1]) == pytest.approx(0.0125)
    assert stdout == ""  # the case's prints went to stderr


def test_setup_returning_none_is_one_line_naming_the_case_file(tmp_path, monkeypatch, capsys):
    f = _user_case(tmp_path, setup_result="None")
    code, _, err = _cli(["run", str(f), "--resolution", "12", "--out", str(tmp_path / "run.nc")], monkeypatch, capsys)
    line = USER_CASE.splitlines().index("    def setup(self, config):") + 1
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"user_case.py, line {line}: setup returned NoneType, expected a sphverify.cases.base.Setup" in err, err
    assert not (tmp_path / "run.nc").exists()


def test_setup_runs_once_and_prints_stay_off_the_json_line(tmp_path, monkeypatch, capsys):
    """Resolution 12 is below the cost probe's 16, so the probe's setup is the run's own: it
    is reused, not made twice; the case's print without a newline goes to stderr."""
    f = _user_case(tmp_path)
    code, stdout, err = _cli(["run", str(f), "--resolution", "12", "--n-outputs", "1", "--threads", "1", "--quiet",
                              "--out", str(tmp_path / "run.nc")], monkeypatch, capsys)
    assert code == 0, err
    assert json.loads(stdout)["status"] == "ok"  # exactly one JSON line on stdout
    assert "progress of my case" in err
    assert (tmp_path / "user_case.py.setup-calls").read_text() == "x"


def test_a_local_helper_module_is_part_of_the_code_key(tmp_path):
    from sphverify.provenance import case_file_hash

    (tmp_path / "helper.py").write_text("SCALE = 1.0\n")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "deep.py").write_text("OFFSET = 0.0\n")
    case = tmp_path / "c.py"
    case.write_text("import numpy\nimport helper\nfrom pkg import deep\nfrom pkg.deep import OFFSET\n")
    first = case_file_hash(str(case))
    (tmp_path / "helper.py").write_text("SCALE = 2.0\n")
    second = case_file_hash(str(case))
    (tmp_path / "pkg" / "deep.py").write_text("OFFSET = 1.0\n")
    third = case_file_hash(str(case))
    (tmp_path / "unrelated.py").write_text("anything\n")  # not imported: no rerun
    assert len({first, second, third}) == 3 and case_file_hash(str(case)) == third


def test_a_case_print_in_sweep_workers_stays_off_the_json_line(tmp_path):
    """Two local worker processes run the case (its metrics print without a newline): the
    sweep's stdout is exactly its JSON summary."""
    import subprocess
    import sys

    f = _user_case(tmp_path)
    toml = tmp_path / "s.toml"
    toml.write_text(f'case = "{f.name}"\n[fixed]\nt_end = 0.01\nn_outputs = 1\nthreads = 1\n'
                    '[sweep]\nresolution = [12, 14]\n')
    r = subprocess.run([sys.executable, "-m", "sphverify.cli", "sweep", str(toml), "--jobs", "2", "--quiet",
                        "--output", str(tmp_path / "out")], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[0])
    assert summary["runs"] == 2 and not summary["failed"] and len(r.stdout.strip().splitlines()) == 1, r.stdout
    assert "progress of my case" in r.stderr
