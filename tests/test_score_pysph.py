"""PySPH's outputs through ``sphverify score`` (``make verify``: PySPH is installed into its venv
on first use, a few minutes). The exact solution written by PySPH's own ``dump`` scores exact,
and the Taylor-Green L1 of a PySPH run equals the case's formula on PySPH's own loader."""
import math
import subprocess

import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.cli import main
from sphverify.io import read_dataset

pytestmark = pytest.mark.verify

DUMP_EXACT = r"""
import sys, numpy as np
from pysph.base.utils import get_particle_array
from pysph.solver.utils import dump
folder = sys.argv[1]
data = np.load(sys.argv[2])
for k, t in enumerate(data["times"]):
    pa = get_particle_array(name="fluid", x=data["x"][k], y=data["y"][k], u=data["u"][k], v=data["v"][k],
                            p=data["p"][k], rho=data["rho"][k], m=data["m"][k])
    dump(f"{folder}/exact_{k:05d}.npz", [pa], {"t": float(t), "dt": 1e-3, "count": k}, detailed_output=True)
"""

LOAD_FINAL = r"""
import sys, numpy as np
from pysph.solver.utils import load
d = load(sys.argv[1]); f = d["arrays"]["fluid"]
np.savez(sys.argv[2], x=f.x.copy(), y=f.y.copy(), u=f.u.copy(), v=f.v.copy(), t=d["solver_data"]["t"])
"""


@pytest.fixture(scope="module")
def venv():
    from sphverify.external.pysph import peer_venv
    from sphverify.external.pysph_env import ensure_peer

    ensure_peer(peer_venv(), log=print)
    return peer_venv()


def _in_venv(venv, program, *args):
    from sphverify.external.pysph import _env, _python

    r = subprocess.run([_python(venv), "-c", program, *map(str, args)], capture_output=True, text=True,
                       env=_env(venv))
    assert r.returncode == 0, r.stderr


def test_exact_solution_dumped_by_pysph_scores_exact(venv, tmp_path):
    from tests.test_score import exact_taylor_green

    run = exact_taylor_green()
    np.savez(tmp_path / "exact.npz", times=run.times, **run.fields)
    folder = tmp_path / "pysph"
    folder.mkdir()
    _in_venv(venv, DUMP_EXACT, folder, tmp_path / "exact.npz")
    code = main(["score", str(folder), "--case", "taylor-green", "--out", str(tmp_path / "s.nc"), "--code-name",
                 "exact", "--code-version", "1", "--scheme", "exact", "--resolution", "16", "--re", "100",
                 "--reference", "none"])
    assert code == 0
    ds = read_dataset(tmp_path / "s.nc")
    # round-off of 256-particle sums (as for the other formats)
    assert np.max(ds["velocity_error_l1"].values) < 1e-13 and np.max(ds["pressure_error_l1"].values) < 1e-13
    assert abs(float(ds["decay_rate_ratio"]) - 1.0) < 1e-10


def test_pysph_taylor_green_l1_is_the_case_formula_on_pysph_s_loader(venv, tmp_path):
    from sphverify.external.pysph import run_example

    out = tmp_path / "run"
    run_example("taylor-green", "edac", 16, 0.1, out, re_=100.0, hdx=1.0, n_outputs=2, venv=venv)
    code = main(["score", str(out), "--case", "taylor-green", "--out", str(tmp_path / "s.nc"), "--scheme", "edac",
                 "--resolution", "16", "--hdx", "1", "--re", "100", "--reference", "none"])
    assert code == 0
    ds = read_dataset(tmp_path / "s.nc")
    final = sorted(out.glob("*_[0-9]*.npz"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))[-1]
    _in_venv(venv, LOAD_FINAL, final, tmp_path / "final.npz")
    with np.load(tmp_path / "final.npz") as z:
        case = load_case("taylor-green")
        pos, vel = np.column_stack([z["x"], z["y"]]), np.column_stack([z["u"], z["v"]])
        expected = case.velocity_error_l1(pos, vel, float(z["t"]), 100.0)
    assert float(ds["time"].values[-1]) == pytest.approx(0.1, abs=1e-12)
    # the same particles and the same formula: equal to round-off
    assert float(ds["velocity_error_l1"].values[-1]) == pytest.approx(expected, rel=1e-12)
    assert ds.attrs["scored_code"] == "PySPH" and ds.attrs["scored_code_version"] == "1.0b2"
    # a folder scored on its own says nothing of PySPH's cost: NaN, not a guess
    assert math.isnan(ds.attrs["run_time_s"])


def test_pysph_elliptical_drop_runs_through_the_case(venv, tmp_path):
    """PySPH's elliptical drop at nx 10: scored in units R, 1/A0; its semi-axis within 5 % of R
    of the ellipse ODE at A0 t = 0.76 (measured 0.0137 at nx 10, 0.0095 at nx 20 in
    studies/pysph_elliptical_drop.toml; the bound is 3.6 times the measured value)."""
    from sphverify.external.pysph import run_and_score

    ds = run_and_score("elliptical-drop", {"scheme": "wcsph", "resolution": 10, "t_end": 0.76, "n_outputs": 2},
                       work=tmp_path, venv=venv)
    assert float(ds["time"].values[-1]) == pytest.approx(0.76, rel=1e-9)
    assert float(ds["semi_axis_error"].values[-1]) < 0.05
    assert float(ds["semi_axis_a_exact"].values[-1]) == pytest.approx(load_case("elliptical-drop").exact(0.76)[0])
    assert ds.attrs["run_time_s"] > 0 and ds.attrs["scheme"] == "wcsph"
