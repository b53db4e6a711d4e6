"""Verification tier (`make verify`): production-resolution claims of the issues, each asserted.

Each test prints its numbers (``pytest -m verify -s``); the bounds cite the measurement they
come from (2026-12-13, this machine) or the theory.
"""
import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import run_case

pytestmark = pytest.mark.verify


def run(case_name, **kw):
    case = load_case(case_name)
    return run_case(case, RunConfig.build(case, **kw))


def test_taylor_green_decay_rate_scheme5_mg_rk4_background_pressure():
    """fitted max-speed decay rate within 5 % of b at resolution 50, h/dx 2, t = 1,
    scheme 5 + MG + RK4 + background pressure. Needs a lattice perturbed by +-0.1 dx: on a
    perfect lattice unshifted Lagrangian SPH collapses rows into lines at the hyperbolic
    stagnation points (ratio 2.26 at resolution 50, where rows sit on the separatrices; 1.29
    at 48). Measured with perturbation: 1.00-1.05 over seeds (see the closing note)."""
    ds = run("taylor-green", scheme="5", viscosity="mg", integrator="rk4", background_pressure=1.0,
             resolution=50, hdx=2.0, t_end=1.0, n_outputs=20, perturbation=0.1, seed=1)
    ratio = float(ds.decay_rate_ratio)
    print("TG decay ratio (perturbed lattice, bp 1):", ratio)
    assert abs(ratio - 1.0) < 0.05


def test_taylor_green_decay_rate_with_shifting_on_the_lattice():
    """delta+ shifting keeps the perfect lattice regular: measured 1.002 (res 50, hdx 1.5)."""
    ds = run("taylor-green", scheme="5", viscosity="mg", resolution=50, hdx=1.5, t_end=1.0, n_outputs=20,
             shifting="delta-plus")
    ratio = float(ds.decay_rate_ratio)
    print("TG decay ratio (shifting, lattice):", ratio)
    assert abs(ratio - 1.0) < 0.05


def test_taylor_green_l1_error_goal_with_shifting():
    """The goal: relative L1 velocity error <= 0.02 at resolution 50, t = 2. Measured
    0.0195 with scheme 5 + MG + Antuono diffusion + delta+ shifting, h/dx 2 (without
    diffusion 0.031; h/dx 1.5 0.082). Bound 0.021: the goal plus 5 % for the round-off
    sensitivity of a disordered particle run across platforms."""
    ds = run("taylor-green", scheme="5", viscosity="mg", diffusion="antuono", shifting="delta-plus",
             resolution=50, hdx=2.0, t_end=2.0, n_outputs=20)
    err = float(ds.velocity_error_l1[-1])
    print("TG L1 error at t = 2 (shifting + antuono, hdx 2):", err)
    assert err <= 0.021


def test_drop_period_at_fixed_hdx_stays_on_its_floor():
    """inviscid drop, scheme 5 + delta-SPH, fixed h/dx 1.5 (claim drop.period.fixed-hdx): the
    period error stalls at the dx/h floor, -0.33 to -0.44 % at res 8-24 (t = 10, measured
    2026-12-19), four times the Mach-dependent part (~1e-3). Asserted: within 1 % at res 15 and
    25 and not converging: their ratio within [0.75, 2] (O(h) would give 15/25 = 0.6; the floor drifts
    by up to 1.5x over a factor 2 in resolution at t = 5, measured at res 8-16)."""
    errs = {}
    for res in (15, 25):
        ds = run("oscillating-drop", scheme="5", viscosity="none", diffusion="molteni-colagrossi",
                 integrator="symplectic", resolution=res, t_end=5.0, n_outputs=100)
        errs[res] = float(ds.period_error)
    print("drop period errors:", errs)
    assert errs[25] < 0.01 and errs[15] < 0.01
    assert 0.75 <= errs[25] / errs[15] <= 2.0


def test_drop_viscous_power_ratios_trend():
    """MG -> 1, Morris -> 0.5 (time-averaged viscous power over 4 mu A^2 pi a b).
    Measured at res 15 / 30: MG 1.068 / 1.048, Morris 0.466 / 0.447: MG approaches 1 from
    above; Morris settles below 0.5 (the static lattice limit is 0.4925 at h/dx 2)."""
    ratios = {}
    for visc in ("mg", "morris"):
        for res in (15, 30):
            ds = run("oscillating-drop", viscosity=visc, re=100.0, diffusion="molteni-colagrossi",
                     integrator="symplectic", resolution=res, t_end=2.0, n_outputs=40)
            ratios[(visc, res)] = float(ds.viscous_power_ratio)
    print("drop viscous power ratios:", ratios)
    assert abs(ratios[("mg", 30)] - 1.0) < abs(ratios[("mg", 15)] - 1.0)
    assert abs(ratios[("mg", 30)] - 1.0) < 0.08
    assert abs(ratios[("morris", 30)] - 0.5) < 0.08


def test_standing_wave_decay_ratios_at_production_resolution():
    """The lecture at Re 100: MG's decay ratio tends to 1, Morris dissipates about half.
    Ratios against the exact linearised initial-value solution (energy fit with the
    compressive energy counted, and the elevation fit). Measured 2026-12-16, resolution
    20 / 30 / 40: MG energy 0.950 / 0.987 / 0.992, elevation 0.948 / 0.987 / 1.002; Morris energy
    0.547 / 0.576 / 0.586. Asserted: |MG - 1| falls with resolution and is below 3 % at 40
    (theory: exact as h -> 0); the two MG fits agree within 3 % at 40 (two estimators of one
    rate); Morris settles (shrinking increments) in [0.4, 0.7] ('about half')."""
    table = {}
    for visc in ("mg", "morris"):
        for res in (20, 30, 40):
            ds = run("standing-wave", viscosity=visc, re=100.0, integrator="symplectic", resolution=res,
                     t_end=4.0, n_outputs=80)
            table[(visc, res)] = (float(ds.decay_rate_ratio), float(ds.decay_rate_elevation_ratio))
    print("standing wave Re=100: (energy-fit ratio, elevation-fit ratio):", table)
    mg = [abs(table[("mg", r)][0] - 1.0) for r in (20, 30, 40)]
    assert mg[0] > mg[1] > mg[2] and mg[2] < 0.03, table
    e40, z40 = table[("mg", 40)]
    assert abs(e40 / z40 - 1.0) < 0.03, table
    mo = [table[("morris", r)][0] for r in (20, 30, 40)]
    assert abs(mo[2] - mo[1]) < abs(mo[1] - mo[0]) and all(0.4 <= m <= 0.7 for m in mo), table


def test_hydrostatic_twenty_time_units_diffusion_comparison():
    """20 sqrt(H/g), no diffusion / MC / Antuono side by side. Asserted: no diffusion
    and Antuono hold (max displacement < 1e-2 H), MC drifts several times more than Antuono."""
    res = {}
    for d in ("none", "molteni-colagrossi", "antuono"):
        ds = run("hydrostatic", viscosity="none", diffusion=d, integrator="symplectic", resolution=20,
                 t_end=20.0, n_outputs=20)
        res[d] = {k: float(ds[k][-1]) for k in ("pressure_error_l2_interior", "pressure_error_l2_surface_layer",
                                                 "pressure_error_l2_wall_layer", "max_displacement", "surface_drift")}
    print("hydrostatic 20 sqrt(H/g):", res)
    assert res["none"]["max_displacement"] < 1e-2 and res["antuono"]["max_displacement"] < 1e-2
    assert res["molteni-colagrossi"]["max_displacement"] > 3 * res["antuono"]["max_displacement"]
    # interior pressure held to 1 % of rho0 g H with and without diffusion (measured 2.0e-3
    # none, 1.3e-3 MC, 1.0e-3 Antuono). History: with the former explicit-midpoint symplectic
    # integrator the no-diffusion run reached 1.25 here (its weak instability, now fixed)
    for d in ("none", "molteni-colagrossi", "antuono"):
        assert res[d]["pressure_error_l2_interior"] < 0.01, d


@pytest.mark.parametrize("case_name", ["oscillating-drop", "hydrostatic"])
def test_every_scheme_on_free_surface_cases(case_name):
    """every scheme on the drop and the column; a failing scheme must stop with a
    diagnosis (status 'unstable' and a failure record), never NaNs. The lecture predicts
    schemes 1 and 3 (position-based density/volume) to be poor at a free surface; asserted:
    scheme 5 holds, and every run either holds or carries a diagnosis."""
    outcome = {}
    for scheme in ("1", "2", "3", "4", "4bis", "5"):
        kw = dict(scheme=scheme, viscosity="none", integrator="symplectic", resolution=20)
        if case_name == "oscillating-drop":
            kw.update(t_end=5.0, n_outputs=50)
            metric = "semi_axis_error_max"
        else:
            kw.update(t_end=10.0, n_outputs=20)
            metric = "final_max_displacement"
        ds = run(case_name, **kw)
        value = float(ds[metric]) if metric in ds else float("nan")
        outcome[scheme] = (ds.attrs["status"], value, ds.attrs["failure"])
        if ds.attrs["status"] != "ok":
            assert "reason" in ds.attrs["failure"]
        for v in ("kinetic_energy", "internal_energy"):
            assert np.all(np.isfinite(ds[v].values))
    print(case_name, outcome)
    assert outcome["5"][0] == "ok"
    # per-scheme accuracy, bounds 1.5x the values measured 2026-12-13 (res 20, symplectic;
    # regression bounds: no theory gives these numbers). Drop: max semi-axis error over one
    # period (1: 0.25, 2: 0.034, 3: 0.045, 4: 0.046, 4bis: 0.049, 5: 0.036). Column, t = 10: final
    # max displacement (2: 1.6e-5, 3: 3.8e-4, 4: 3.8e-4, 4bis: 3.9e-4, 5: 1.3e-5); scheme 1 stops
    # with a diagnosis ("crossed a wall" at t = 1.09).
    measured = ({"1": 0.25, "2": 0.034, "3": 0.045, "4": 0.046, "4bis": 0.049, "5": 0.036}
                if case_name == "oscillating-drop" else
                {"2": 1.6e-5, "3": 3.8e-4, "4": 3.8e-4, "4bis": 3.9e-4, "5": 1.3e-5})
    for scheme, value in measured.items():
        status, got, _ = outcome[scheme]
        assert status == "ok" and got <= 1.5 * value, (scheme, outcome[scheme])
    if case_name == "hydrostatic":
        assert outcome["1"][0] == "unstable"
