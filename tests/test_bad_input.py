"""Every invalid input of the README's table gets a clear error naming the parameter, before any
work starts, and leaves nothing half-written. The table in docs/bad_input.md is generated from
BAD_INPUTS (``python tests/test_bad_input.py``) and checked against it here."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


def _api(fn):
    """Wrap a Python-API call so every row is a zero-argument callable."""
    return fn


def _sim(**kw):
    from solver import Box, LinearEOS, Particles, Simulation

    n = 12
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    base = dict(particles=Particles(pos=pos, vel=np.zeros_like(pos), rho=1.0, volume=dx * dx),
                box=Box((0, 0), (1, 1), (True, True)), h=1.5 * dx, eos=LinearEOS(c0=10.0))
    base.update(kw)
    return Simulation(**base)


def _particles(**kw):
    from solver import Particles

    base = dict(pos=np.zeros((4, 2)) + np.arange(4)[:, None], vel=np.zeros((4, 2)), rho=1.0, volume=1.0)
    base.update(kw)
    return Particles(**base)


# (where, what is wrong, command-line args or a callable, expected fragment of the message)
CLI = "cli"
API = "api"
STUDY = "study"  # (TOML text, extra CLI args): written to a file and run with `sphverify sweep --dry-run`
THRESH = "thresholds"  # TOML text of a thresholds file, checked with `sphverify check`
CASEFILE = "case file"  # Python source of a user case file, run with `sphverify run FILE --out ...`
# CLI rows: "TMP/x" is a path in the test's folder; FIXTURES names files made there first
FIXTURES = {
    "foreign.nc": "a text file that sphverify did not write",
    "old.nc": "a dataset sphverify wrote",
    "adir.nc": "a directory",
    "mycase.py": "a copy of the example case in examples/",
    "c.npz": "an existing checkpoint",
    "fakerun.nc": "a run dataset of a configuration no threshold matches",
    "badconfig.nc": "a run dataset whose config attribute is not JSON",
    "badcombined.nc": "a study dataset whose config variable is not JSON",
}
_CASE_HEAD = ("import numpy as np\nfrom solver import Box, Particles\n"
              "from sphverify.cases.base import Case, Setup, lattice\nfrom sphverify.config import Option\n")
_CASE_BODY = ("    def setup(self, config):\n        n = config.resolution\n        dx = 1.0 / n\n"
              "        pos = lattice(n, n, dx)\n"
              "        return Setup(particles=Particles(pos=pos, vel=np.zeros_like(pos), rho=1.0, volume=dx * dx),\n"
              "                     box=Box((0, 0), (1, 1), (True, True)), h=config.hdx * dx, dx=dx, c0=10.0)\n")


def _case_source(params="()", extra=""):
    return (_CASE_HEAD + "class C(Case):\n    name = 'c'\n    default_t_end = 0.01\n"
            f"    parameters = {params}\n" + _CASE_BODY + extra + "CASE = C()\n")


_BIG_AXIS = "[" + ", ".join(str(16 + i) for i in range(1000)) + "]"
BAD_INPUTS = [
    (CLI, "unknown scheme", ["run", "taylor-green", "--scheme", "6"], "--scheme: '6' is not accepted"),
    (CLI, "h/dx below the kernel's minimum", ["run", "taylor-green", "--hdx", "0.9"], "--hdx: 0.9 is below the minimum"),
    (CLI, "h/dx out of range", ["run", "taylor-green", "--hdx", "9"], "--hdx: 9.0 is out of range"),
    (CLI, "negative resolution", ["run", "taylor-green", "--resolution", "-3"], "--resolution: -3 is out of range"),
    (CLI, "resolution too small for the periodic box", ["run", "taylor-green", "--resolution", "6"], "--resolution: 6 is too small"),
    (CLI, "resolution not an integer", ["run", "taylor-green", "--resolution", "20.5"], "--resolution: expected int"),
    (CLI, "CFL above the RK4 bound", ["run", "taylor-green", "--cfl", "2.5"], "--cfl: 2.5 is out of range"),
    (CLI, "CFL above the symplectic bound", ["run", "taylor-green", "--integrator", "symplectic", "--cfl", "1.5"], "stability bound 1 of the symplectic"),
    (CLI, "CFL zero", ["run", "taylor-green", "--cfl", "0"], "--cfl: 0.0 is out of range"),
    (CLI, "unknown kernel", ["run", "taylor-green", "--kernel", "gauss"], "--kernel: 'gauss' is not accepted"),
    (CLI, "unknown viscosity", ["run", "taylor-green", "--viscosity", "sph"], "--viscosity: 'sph' is not accepted"),
    (CLI, "unknown integrator", ["run", "taylor-green", "--integrator", "euler"], "--integrator: 'euler' is not accepted"),
    (CLI, "diffusion with a scheme that has no continuity equation", ["run", "taylor-green", "--scheme", "3", "--diffusion", "antuono"], "--diffusion: antuono is defined for schemes 2 and 5"),
    (CLI, "background pressure with a free surface", ["run", "hydrostatic", "--background-pressure", "1"], "--background-pressure: must be 0 for case hydrostatic"),
    (CLI, "volume-matrix masses for a scheme other than 1", ["run", "taylor-green", "--mass-init", "volume-matrix"], "--mass-init: volume-matrix applies to scheme 1"),
    (CLI, "case parameter of the wrong type", ["run", "taylor-green", "--re", "abc"], "--re: expected float"),
    (CLI, "negative end time", ["run", "taylor-green", "--t-end", "-1"], "--t-end: -1.0 is out of range"),
    (CLI, "zero outputs", ["run", "taylor-green", "--n-outputs", "0"], "--n-outputs: 0 is out of range"),
    (CLI, "lattice perturbation above half a spacing", ["run", "taylor-green", "--perturbation", "0.8"], "--perturbation: 0.8 is out of range"),
    (CLI, "Mach number above 0.3", ["run", "oscillating-drop", "--mach", "0.5"], "--mach: 0.5 is out of range"),
    (CLI, "unknown case", ["run", "dam-break"], "case: unknown case 'dam-break'"),
    (CLI, "case file that does not exist", ["run", "nowhere/my_case.py"], "case: file 'nowhere/my_case.py' does not exist"),
    (CLI, "threads = 0", ["run", "taylor-green", "--threads", "0"], "--threads: 0 is out of range"),
    (CLI, "Tait EOS for the hydrostatic reference", ["run", "hydrostatic", "--eos", "tait"], "--eos: the hydrostatic reference is derived for the linear EOS"),
    (CLI, "unknown command", ["simulate"], "unknown command 'simulate'"),
    (STUDY, "unknown key in a study file", 'case = "taylor-green"\nbogus = 1\n[sweep]\nresolution = [16]\n', "unknown key(s) bogus"),
    (STUDY, "bad option value in a study file", 'case = "taylor-green"\n[fixed]\nscheme = "9"\n[sweep]\nresolution = [16]\n', "[fixed]: scheme: --scheme: '9' is not accepted"),
    (STUDY, "unknown sweep axis in a study file", 'case = "taylor-green"\n[sweep]\nresolutoin = [16]\n', "unknown option 'resolutoin'"),
    (STUDY, "empty sweep axis in a study file", 'case = "taylor-green"\n[sweep]\nresolution = []\n', "expected a non-empty list of values"),
    (STUDY, "study file that is not valid TOML", 'case = "taylor-green"\n[sweep]\nresolution = [16\n', "not valid TOML"),
    (STUDY, "study case that does not exist", 'case = "dam-break"\n[sweep]\nresolution = [16]\n', "unknown case 'dam-break'"),
    (THRESH, "threshold with neither max nor min", '[[threshold]]\ncase = "taylor-green"\nmetric = "velocity_error_l1"\n', "needs max or min"),
    (THRESH, "threshold with an unknown key", '[[threshold]]\ncase = "taylor-green"\nmetric = "velocity_error_l1"\nmax = 1.0\nlimit = 2\n', "limit"),
    (CLI, "corrupt dataset given to check", ["check", "CORRUPT"], "is not a readable netCDF file"),
    (API, "particle positions with NaN", lambda: _particles(pos=np.full((4, 2), np.nan)), "particles: pos contains non-finite values"),
    (API, "particle arrays of mismatched shape", lambda: _particles(vel=np.zeros((3, 2))), "particles: pos and vel must have shape"),
    (API, "non-positive density", lambda: _particles(rho=-1.0), "particles: rho and volume must be > 0"),
    (API, "unknown integrator", lambda: _sim(integrator="leapfrog"), "integrator: unknown integrator 'leapfrog'"),
    (API, "CFL above the integrator's bound", lambda: _sim(integrator="symplectic", cfl=1.2), "cfl: must be in (0, 1.0]"),
    (API, "diffusion with scheme 1", lambda: _sim(scheme="1", diffusion=__import__("solver").AntuonoDiffusion()), "diffusion: delta-SPH density diffusion is defined for schemes 2 and 5"),
    (API, "non-positive speed of sound", lambda: __import__("solver").LinearEOS(c0=0.0), "c0: speed of sound must be > 0"),
    (API, "negative viscosity", lambda: __import__("solver").MonaghanGingoldViscosity(mu=-1.0), "viscosity mu must be >= 0"),
    (API, "delta outside [0, 1]", lambda: __import__("solver").MolteniColagrossiDiffusion(delta=2.0), "delta: density-diffusion coefficient must be in [0, 1]"),
    (API, "box with hi below lo", lambda: __import__("solver").Box((0, 0), (-1, 1)), "box: hi[0] must exceed lo[0]"),
    (API, "kernel support wider than half the periodic box", lambda: _sim(h=0.3), "must be below half the periodic length"),
    (API, "kernel in 4 dimensions", lambda: __import__("solver").WendlandC2(dim=4), "kernel dim must be 2 or 3"),
    (API, "wall on a third axis", lambda: __import__("solver.walls", fromlist=["Wall"]).Wall(2, 0.0), "wall axis must be 0 or 1"),
    (API, "unknown wall condition", lambda: __import__("solver.walls", fromlist=["MirrorWalls"]).MirrorWalls((__import__("solver.walls", fromlist=["Wall"]).Wall(1, 0.0),), kind="sticky"), "walls: kind must be 'free-slip' or 'no-slip'"),
    (API, "shifting coefficient R outside [0, 1]", lambda: __import__("solver").DeltaPlusShifting(R=2.0), "shifting: R must be in [0, 1]"),
    (API, "negative end time in Simulation.run", lambda: _sim().run(-1.0), "t_end: must be finite and > 0"),
    (API, "missing dataset file", lambda: __import__("sphverify.io", fromlist=["read_dataset"]).read_dataset("no/such.nc"), "dataset 'no/such.nc' does not exist"),
    # hardening: abbreviations, outputs, cost guards, checkpoints, case files, names, API
    (CLI, "abbreviated option (--re for --resolution)", ["run", "hydrostatic", "--re", "100"], "unrecognized arguments: --re 100"),
    (CLI, "abbreviated option of another command", ["sweep", "studies/taylor_green_quick.toml", "--dry"], "unrecognized arguments: --dry"),
    (CLI, "empty output path", ["run", "taylor-green", "--out="], "--out: an empty path"),
    (CLI, "output path that is a directory", ["run", "taylor-green", "--out", "TMP/adir.nc"], "is a directory"),
    (CLI, "output in a place that cannot be written", ["run", "taylor-green", "--out", "/proc/sphverify_out.nc"], "--out: cannot write in '/proc'"),
    (CLI, "output onto the case file", ["run", "TMP/mycase.py", "--out", "TMP/mycase.py"], "--out: "),
    (CLI, "output onto a file sphverify did not write", ["run", "taylor-green", "--out", "TMP/foreign.nc"], "exists and was not written by sphverify"),
    (CLI, "existing dataset without --overwrite", ["run", "taylor-green", "--out", "TMP/old.nc"], "exists; pass --overwrite to replace it"),
    (CLI, "report PDF onto a study dataset", ["report", "--reports", "TMP/", "--out-pdf", "TMP/old.nc"], "--out-pdf: "),
    (CLI, "two outputs of one command on one file", ["workprecision", "--out", "TMP/a.nc", "--physics-cost", "TMP/a.nc"], "is also given as --out"),
    (CLI, "resolution past the particle limit", ["run", "taylor-green", "--resolution", "4000"], "above the limit of 4,000,000 particles"),
    (CLI, "output times closer than the time step", ["run", "taylor-green", "--n-outputs", "100000"], "--n-outputs: 100000 outputs over t_end 1 are"),
    (CLI, "Mach number giving millions of steps", ["run", "taylor-green", "--mach", "1e-7"], "above the limit of 1,000,000 steps"),
    (CLI, "stability tolerance zero", ["stability", "--tol", "0", "--out", "TMP/s.nc"], "--tol: 0.0 is out of range"),
    (CLI, "stability tolerance below the minimum", ["stability", "--tol", "1e-300", "--out", "TMP/s.nc"], "--tol: 1e-300 is out of range"),
    (CLI, "existing checkpoint without --resume", ["run", "taylor-green", "--checkpoint", "TMP/c.npz"], "exists; pass --resume"),
    (CLI, "resume without a checkpoint path", ["run", "taylor-green", "--resume"], "--resume: needs --checkpoint"),
    (CLI, "resume from a missing checkpoint", ["run", "taylor-green", "--checkpoint", "TMP/none.npz", "--resume"], "does not exist"),
    (CASEFILE, "case file with a syntax error", _CASE_HEAD + "class C(Case:\n", ", line 5: SyntaxError"),
    (CASEFILE, "case file that raises when loaded", _CASE_HEAD + "raise RuntimeError('boom')\n", ", line 5: RuntimeError: boom"),
    (CASEFILE, "case parameter named like a run option", _case_source('(Option("resolution", 10, int, "n", low=1),)'), "parameter 'resolution' has the name of a run option"),
    (CASEFILE, "case parameter default outside its own range", _case_source('(Option("re", 0.5, float, "Re", low=1.0, high=10.0),)'), "its own default 0.5 is not accepted"),
    (STUDY, "study named ..", 'case = "taylor-green"\nname = ".."\n[sweep]\nresolution = [16]\n', "name: '..' must be letters"),
    (STUDY, "study with a million points", f'case = "taylor-green"\n[sweep]\nresolution = {_BIG_AXIS}\nseed = {_BIG_AXIS}\n', "1,000,000 study points, above the limit"),
    (API, "skin NaN", lambda: _sim(skin=float("nan")), "skin: expected a finite skin"),
    (API, "density band of NaN", lambda: _sim(density_band=(float("nan"), float("nan"))), "density_band: expected finite"),
    (API, "periodic flags that are not booleans", lambda: __import__("solver").Box((0, 0), (1, 1), ("no", "no")), "box: periodic must be two booleans"),
    (API, "threads = 0 in the API", lambda: _sim(threads=0), "threads: expected an integer in [1,"),
    (API, "fractional threads", lambda: _sim(threads=1.7), "threads: expected an integer in [1,"),
    (API, "boolean threads", lambda: _sim(threads=True), "threads: expected an integer in [1,"),
    (API, "more threads than available", lambda: _sim(threads=10**6), "threads: expected an integer in [1,"),
    (API, "infinite speed of sound", lambda: __import__("solver").LinearEOS(c0=float("inf")), "c0: speed of sound must be > 0 and finite"),
    # second round: option ranges and combinations, inputs that are not what they claim
    (CLI, "convergence fit range with NaN", ["convergence", "TMP/fakerun.nc", "--fit-range", "nan", "24"], "--fit-range: nan 24 must be two finite positive values"),
    (CLI, "convergence fit range reversed", ["convergence", "TMP/fakerun.nc", "--fit-range", "24", "16"], "--fit-range: LO 24 must be below HI 16"),
    (CLI, "convergence target error negative", ["convergence", "TMP/fakerun.nc", "--target", "-1"], "--target: -1 must be a finite error > 0"),
    (CLI, "convergence of a run dataset", ["convergence", "TMP/fakerun.nc"], "not a sphverify study dataset"),
    (CLI, "convergence of a file that is not netCDF", ["convergence", "TMP/foreign.nc"], "is not a readable netCDF file"),
    (CLI, "run dataset whose config is not JSON", ["check", "TMP/badconfig.nc"], "is not a run configuration (not valid JSON)"),
    (CLI, "study dataset whose config is not JSON", ["check", "TMP/badcombined.nc"], "is not a run configuration (not valid JSON)"),
    (CLI, "--allow-unmatched with nothing matched", ["check", "TMP/fakerun.nc", "--allow-unmatched"], "nothing was checked"),
    (CLI, "report thresholds file that does not exist", ["report", "--reports", "TMP/", "--thresholds", "TMP/missing.toml"], "--thresholds: thresholds: file"),
    (CLI, "sweep scheduler that is no address", ["sweep", "studies/taylor_green_quick.toml", "--dry-run", "--scheduler", "nonsense"], "--scheduler: 'nonsense' is not a scheduler address"),
    (CLI, "corrected viscosity on an inviscid case", ["run", "hydrostatic", "--viscosity", "corrected"], "--viscosity: corrected discretises the physical viscosity"),
    (CLI, "checkpoint name too long for its configuration record", ["run", "taylor-green", "--checkpoint", "TMP/" + "c" * 230 + ".npz"], "--checkpoint: the file name is 246 bytes"),
    (CLI, "output name too long for its temporary file", ["run", "taylor-green", "--out", "TMP/" + "x" * 242 + ".nc"], "the file name is 245 bytes; at most 233"),
    (THRESH, "order threshold without min", '[[threshold]]\ncase = "taylor-green"\nmetric = "velocity_error_l1"\nstatistic = "observed_order"\norigin = "order"\nmax = 3.0\n', "min: required for an order threshold"),
    (THRESH, "theory origin on a measured cost", '[[threshold]]\ncase = "taylor-green"\nmetric = "wall_time_s"\norigin = "theory"\nmax = 10.0\n', "wall_time_s is a measured cost"),
    (CLI, "volume-matrix masses on a case with walls", ["run", "hydrostatic", "--scheme", "1", "--mass-init", "volume-matrix"], "--mass-init: volume-matrix is not available for case hydrostatic, which has walls"),
    (CLI, "momentum projection on a case with walls", ["run", "hydrostatic", "--scheme", "corrected", "--momentum-projection", "on"], "--momentum-projection: on is not available for case hydrostatic"),
    (CLI, "second-order shifting correction with walls", ["run", "hydrostatic", "--shifting", "ipst", "--shift-taylor-order", "2"], "--shift-taylor-order: 2 is not available for case hydrostatic"),
    (CLI, "lagged diffusion with the corrected scheme", ["run", "taylor-green", "--scheme", "corrected", "--diffusion", "antuono-lagged"], "--diffusion: antuono-lagged is built into the lecture schemes' force loop"),
    (STUDY, "study point the solver would refuse at run time (not exit 3 later)", 'case = "hydrostatic"\n[fixed]\nscheme = "1"\n[sweep]\nmass_init = ["plain", "volume-matrix"]\n', "run mass_init=volume-matrix: --mass-init: volume-matrix is not available"),
    (STUDY, "refinement path whose h/dx law leaves the range", 'case = "taylor-green"\n[fixed]\nt_end = 0.01\n[sweep]\nresolution = [16]\nhdx = [1.5]\n[convergence]\nmetric = "velocity_error_l1"\n[[convergence.path]]\nname = "p"\nhdx_law = { coefficient = 2.0, exponent = 0.25 }\nresolutions = [16, 128]\n', "reference not given, so it is 1"),
]


def _ids():
    return [f"{w}-{i:02d}" for i, (w, *_rest) in enumerate(BAD_INPUTS)]


class _Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def _cli(args, monkeypatch, capsys):
    """``sphverify ARGS`` in this process (the same ``main`` the console script calls; an
    interpreter start per row would cost ~1 s each): exit code, stdout, stderr."""
    from sphverify.cli import main

    monkeypatch.chdir(REPO)
    capsys.readouterr()
    code = main(list(args))
    out = capsys.readouterr()
    return _Result(code, out.out, out.err)


@pytest.mark.parametrize("where,what,call,fragment", BAD_INPUTS, ids=_ids())
def test_bad_input_is_refused_with_a_clear_error(tmp_path, monkeypatch, capsys, where, what, call, fragment):
    if where in (STUDY, THRESH):
        f = tmp_path / "input.toml"
        f.write_text(call)
        if where == STUDY:
            args = ["sweep", str(f), "--dry-run", "--output", str(tmp_path / "study_out")]
        else:
            args = ["check", str(REPO / "reference_data"), "--thresholds", str(f)]
        r = _cli(args, monkeypatch, capsys)
        assert r.returncode == 2, (r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and fragment in lines[0], r.stderr
        assert not (tmp_path / "study_out").exists()
    elif where in (CLI, CASEFILE):
        out = tmp_path / "out.nc"
        if where == CASEFILE:
            (tmp_path / "case_file.py").write_text(call)
            call = ["run", str(tmp_path / "case_file.py"), "--resolution", "8"]
        made = _make_fixtures(tmp_path, call)
        call = [str(tmp_path / "corrupt.nc") if a == "CORRUPT" else a for a in call]
        call = [str(tmp_path / a[4:]) if a.startswith("TMP/") else a for a in call]
        if "check" in call:
            (tmp_path / "corrupt.nc").write_text("not a netCDF file\n")
            made.add("corrupt.nc")
        own_out = any(a == "--out" or a.startswith("--out=") for a in call)
        args = list(call) + (["--out", str(out)] if call[0] == "run" and not own_out else [])
        r = _cli(args, monkeypatch, capsys)
        assert r.returncode == 2, (r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr  # one line, no traceback
        assert fragment in lines[0], lines[0]
        if where == CASEFILE:
            assert "case_file.py" in lines[0], lines[0]  # names the file
            made.add("case_file.py")
        left = [p.name for p in tmp_path.iterdir() if p.name not in made and p.name != "__pycache__"]
        assert not out.exists() and not left, left  # nothing half-written
    else:
        with pytest.raises((ValueError, FileNotFoundError)) as e:
            call()
        assert fragment in str(e.value), str(e.value)


def _make_fixtures(tmp_path, call) -> set:
    """The FIXTURES a row's arguments name, made in ``tmp_path``; returns their names."""
    import shutil

    import xarray as xr

    from sphverify.io import write_dataset

    made = set()
    for a in call:
        name = a[4:] if a.startswith("TMP/") else None
        if name not in FIXTURES:
            continue
        path = tmp_path / name
        if name == "foreign.nc":
            path.write_text("my own notes, not a dataset\n")
        elif name == "old.nc":
            write_dataset(xr.Dataset({"a": ("t", np.arange(3.0))}), path)
        elif name == "adir.nc":
            path.mkdir()
        elif name == "mycase.py":
            shutil.copy(sorted((REPO / "examples").glob("*.py"))[0], path)  # the README's example case
        elif name == "c.npz":
            np.savez(path, meta=np.array("{}"))
        elif name == "badcombined.nc":
            write_dataset(xr.Dataset({"status": ("resolution", np.array(["ok"], dtype=object)),
                                      "config": ("resolution", np.array(["{oops"], dtype=object))},
                                     coords={"resolution": [16]}, attrs={"study": "fake", "case": "taylor-green"}), path)
        elif name in ("fakerun.nc", "badconfig.nc"):
            import json

            config = "{not json" if name == "badconfig.nc" else json.dumps({"case": "taylor-green", "resolution": 999})
            write_dataset(xr.Dataset({"velocity_error_l1": ("time", [0.1, 0.2])}, coords={"time": [0.0, 1.0]},
                                     attrs={"config": config, "status": "ok", "case": "taylor-green"}), path)
        made.add(name)
    return made


def test_fixtures_are_not_changed_by_a_refused_command(tmp_path):
    """The refused commands of the table leave their inputs as they were (the case file
    stays Python, the foreign file keeps its text); as separate processes, the console
    script's way."""
    made = _make_fixtures(tmp_path, ["TMP/mycase.py", "TMP/foreign.nc"])
    before = {n: (tmp_path / n).read_bytes() for n in made}
    for out in ("mycase.py", "foreign.nc"):
        src = "TMP/mycase.py" if out == "mycase.py" else "taylor-green"
        args = ["run", str(tmp_path / src[4:]) if src.startswith("TMP/") else src, "--out", str(tmp_path / out)]
        r = subprocess.run([sys.executable, "-m", "sphverify.cli", *args], capture_output=True, text=True, cwd=REPO)
        assert r.returncode == 2, r.stderr
    assert {n: (tmp_path / n).read_bytes() for n in made} == before


def test_truncated_dataset_is_refused(tmp_path):
    """A truncated netCDF file (an interrupted copy) gets an error naming the file."""
    import xarray as xr

    from sphverify.io import read_dataset, write_dataset

    good = tmp_path / "good.nc"
    write_dataset(xr.Dataset({"a": ("t", np.arange(100.0))}), good)
    bad = tmp_path / "bad.nc"
    bad.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="is not a readable netCDF file"):
        read_dataset(bad)


def test_documented_smallest_hdx_is_the_code_s():
    """The kernels table of docs/schemes.md and the --hdx help state the minima the check
    (RunConfig.validate) applies, kernel by kernel."""
    import re

    from solver.kernels import KERNELS
    from sphverify.config import RUN_OPTIONS

    rows = {m.group(1): float(m.group(2)) for m in
            re.finditer(r"^\| `([a-z0-9-]+)`[^\n]*\| ([0-9.]+) \|$", (REPO / "docs" / "schemes.md").read_text(), re.M)}
    assert rows == {name: k.min_hdx for name, k in KERNELS.items()}
    help_text = next(o.help for o in RUN_OPTIONS if o.name == "hdx")
    assert all(f"{name} {k.min_hdx:g}" in help_text for name, k in KERNELS.items())


DOC = REPO / "docs" / "bad_input.md"
DOC_HEAD = """# Bad input

Every row is a test (`tests/test_bad_input.py`, from whose `BAD_INPUTS` this file is generated:
`python tests/test_bad_input.py > docs/bad_input.md`; the test suite checks that it is current).
CLI errors are one line, exit code 2, before any work starts, and leave no output file. Study
files and threshold files are validated the same way (unknown keys and bad values name the key).
More faults of the same kind, each with its test, are in `tests/test_hardening.py` (files the
toolkit did not write, hand-edited or stale datasets, user cases that misbehave).

"""


def test_bad_input_doc_is_generated_from_the_table():
    assert DOC.read_text() == DOC_HEAD + markdown_table() + "\n", \
        "docs/bad_input.md is out of date: python tests/test_bad_input.py > docs/bad_input.md"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table():
    rows = ["| where | invalid input | error (fragment) |", "|---|---|---|"]
    for where, what, call, fragment in BAD_INPUTS:
        shown = [a if len(a) <= 40 else a[:12] + "..." + a[-6:] for a in call] if where == CLI else []
        place = {CLI: "CLI `sphverify " + " ".join(shown) + "`" if where == CLI else "",
                 STUDY: "study file (`sphverify sweep`)", THRESH: "thresholds file (`sphverify check`)",
                 CASEFILE: "case file (`sphverify run FILE.py`)", API: "Python API"}[where]
        rows.append(f"| {_cell(place)} | {_cell(what)} | `{_cell(fragment)}` |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(DOC_HEAD + markdown_table())
