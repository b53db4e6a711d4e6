"""Taylor-Green end to end: every scheme, MG vs Morris, the dataset contract, bad input."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sphverify.cases import load_case
from sphverify.config import ConfigError, RunConfig
from sphverify.runner import run_case

REPO = Path(__file__).resolve().parent.parent
CASE = load_case("taylor-green")
SHORT = dict(resolution=20, hdx=1.5, t_end=0.1, n_outputs=5, background_pressure=1.0)


def short_run(**kw):
    return run_case(CASE, RunConfig.build(CASE, **{**SHORT, **kw}))


@pytest.fixture(scope="module")
def runs():
    return {(s, v): short_run(scheme=s, viscosity=v) for s in ("1", "2", "3", "4", "4bis", "5")
            for v in ("mg", "morris")}


# Measured on 2026-12-13 (resolution 20, hdx 1.5, t = 0.1, background pressure 1, RK4):
# velocity_error_l1 = 0.043 (scheme 1), 0.037 (2, 3, 4, 5), 0.0365 (4bis) with MG; bound 1.5x
# the worst, 0.065, so a regression of the pressure or viscous terms (errors of O(1)) fails.
@pytest.mark.parametrize("scheme", ["1", "2", "3", "4", "4bis", "5"])
def test_short_run_velocity_error_below_measured_bound(runs, scheme):
    ds = runs[(scheme, "mg")]
    assert ds.attrs["status"] == "ok"
    assert float(ds.velocity_error_l1[-1]) < 0.065
    # momentum is an invariant of the periodic box too (translation symmetry)
    assert abs(float(ds.linear_momentum_x[-1])) < 1e-12 and abs(float(ds.linear_momentum_y[-1])) < 1e-12


@pytest.mark.parametrize("scheme", ["1", "2", "3", "4", "4bis", "5"])
def test_mg_and_morris_agree_without_free_surface(runs, scheme):
    """Both terms tend to mu lap u when div u = 0 and there is no surface. Measured max-speed
    difference 1.3e-2 of U at t = 0.1 (MG's extra eta^2 and lattice error, see
    test_viscous_operators_on_quadratic_fields); bound 2e-2 of U, while the viscous decay
    itself over this time is 7.6e-2 of U, so a wrong term (e.g. a missing factor 2) fails."""
    a, b = runs[(scheme, "mg")], runs[(scheme, "morris")]
    assert np.max(np.abs(a.max_speed.values - b.max_speed.values)) < 2e-2


def test_energy_budget_closes(runs):
    """E_k + E_c + integral P_v dt is constant up to the RK4 error: measured 3e-10 of E_k(0)."""
    ds = runs[("5", "mg")]
    assert np.max(np.abs(ds.energy_balance_residual.values)) < 1e-7 * float(ds.kinetic_energy[0])
    assert float(ds.viscous_dissipated_energy[-1]) > 0.01 * float(ds.kinetic_energy[0])


REQUIRED_VARS = ["kinetic_energy", "internal_energy", "potential_energy", "viscous_dissipated_energy",
                 "linear_momentum_x", "linear_momentum_y", "angular_momentum", "velocity_error_l1",
                 "max_speed", "max_speed_exact", "pressure_error_l1"]
REQUIRED_ATTRS = ["case", "scheme", "viscosity", "kernel", "hdx", "resolution", "n_particles", "n_steps",
                  "wall_time_s", "threads", "sphverify_version", "git_commit", "config"]


def test_cli_run_writes_the_dataset_contract(tmp_path):
    out = tmp_path / "tg.nc"
    cmd = [sys.executable, "-m", "sphverify.cli", "run", "taylor-green", "--scheme", "5", "--viscosity", "mg",
           "--resolution", "16", "--hdx", "1.5", "--t-end", "0.05", "--out", str(out), "--threads", "1", "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(out)
    assert "time" in ds.dims
    for v in REQUIRED_VARS:
        assert v in ds and ds[v].dims == ("time",), v
    for a in REQUIRED_ATTRS:
        assert a in ds.attrs, a
    cfg = json.loads(ds.attrs["config"])
    assert cfg["resolution"] == 16 and cfg["scheme"] == "5" and cfg["case_params"]["re"] == 100.0
    assert ds.attrs["n_particles"] == 256 and ds.attrs["threads"] == 1
    assert float(ds.max_speed_exact[0]) == 1.0


def test_user_case_file_runs_through_the_cli(tmp_path):
    out = tmp_path / "shear.nc"
    cmd = [sys.executable, "-m", "sphverify.cli", "run", "examples/shear_wave.py", "--resolution", "20",
           "--t-end", "0.2", "--viscosity", "morris", "--out", str(out), "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(out)
    # measured 0.24 % at this resolution 20 (2026-12-16); the decay over t = 0.2 is 8 %, so 2 % catches a
    # wrong viscous term (a missing one leaves an 8 % error)
    assert float(ds.velocity_error_l1[-1]) < 0.02


@pytest.mark.parametrize("args,message", [
    (["--scheme", "6"], "--scheme"),
    (["--hdx", "0.9"], "--hdx"),
    (["--resolution", "-3"], "--resolution"),
    (["--resolution", "6"], "--resolution"),
    (["--cfl", "1.5", "--integrator", "symplectic"], "--cfl"),
    (["--cfl", "3"], "--cfl"),
    (["--kernel", "gauss"], "--kernel"),
    (["--viscosity", "sph"], "--viscosity"),
    (["--diffusion", "antuono", "--scheme", "3"], "--diffusion"),
    (["--re", "abc"], "--re"),
    (["--t-end", "-1"], "--t-end"),
    (["--mass-init", "volume-matrix", "--scheme", "5"], "--mass-init"),
])
def test_bad_cli_input_gets_a_one_line_error_naming_the_option(tmp_path, capsys, args, message):
    # in-process, through the console script's function (a process start per row costs ~1.5 s)
    from sphverify.cli import main

    out = tmp_path / "x.nc"
    code = main(["run", "taylor-green", "--out", str(out), *args])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert not out.exists()


def test_help_documents_defaults_and_ranges():
    r = subprocess.run([sys.executable, "-m", "sphverify.cli", "run", "taylor-green", "--help"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    for needle in ("--hdx", "default: 1.5", "--cfl", "--re", "default: 100.0", "one of 1, 2, 3, 4, 4bis, 5"):
        assert needle in text, needle


def test_config_rejects_unknown_option():
    with pytest.raises(ConfigError, match="unknown option"):
        RunConfig.build(CASE, resolutoin=20)


def test_disabled_physics_is_compiled_out():
    """The specialised loop without viscosity has no viscous arithmetic: MG adds a division by
    (r^2 + eta^2) per pair, so the inviscid build's LLVM IR has fewer fdiv instructions."""
    from sphverify.runner import build_simulation

    from numba import njit

    counts = {}
    for visc in ("none", "mg"):
        sim = build_simulation(CASE, RunConfig.build(CASE, **{**SHORT, "viscosity": visc}))
        # cached code cannot be inspected: recompile the same generated function uncached
        fresh = njit(sim.rhs.pair_forces.py_func)
        y, n = sim.state, sim.n
        rho, vol, p = sim.fields(y)
        fresh(y.pos, y.vel, rho, vol, sim.mass, p, sim._grad_rho, sim.nbr, sim.count, sim.lengths, sim.par, n,
              np.empty((n, 2)), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 2)))
        ir = "\n".join(fresh.inspect_llvm().values())
        counts[visc] = ir.count(" fdiv ")
    assert counts["none"] < counts["mg"], counts
    print(counts)
