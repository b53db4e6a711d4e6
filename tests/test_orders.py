"""Observed orders of the solver, asserted where theory predicts them (reduced studies of the
fast suite; ``tests/test_orders_verify.py`` (make verify) runs the same at production resolution).

Each test says what theory predicts, where from, and the baseline measured on this machine.
Where the solver does not reach the theory, the test asserts the theory anyway and is marked
``xfail(strict=True)`` with the measured numbers: the verdict is FAIL or INCONCLUSIVE, the
suite says so, and the mark must go the day the solver converges (a strict xfail that passes
fails the suite).
"""
from pathlib import Path

import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.convergence import PASS, convergence_from_study, fit_verdict, observed_order
from sphverify.runner import run_case
from sphverify.sweep import load_study, run_study

STUDIES = Path(__file__).resolve().parent.parent / "studies"


def test_taylor_green_converges_along_h_dx075_path(tmp_path):
    """Quinlan et al. (2006): along h ~ dx^(1 - eps) the smoothing error O(h^2) falls as
    dx^(2 (1 - eps)) = dx^1.5 for eps = 0.25, with the dx/h error falling as well. The verdict
    (order >= 1.5 - 0.2) is the toolkit's own, and holds under the study's 1 % change of the
    time step (its perturbation axis: a verdict that flips is INCONCLUSIVE). Measured
    2026-12-19 (the step no longer set by the outputs): order 1.449, spread 0.021 over dt x
    0.99 / 1 / 1.01, over resolutions 16, 24, 32 (local orders 1.09, 2.01), L1 0.0562 / 0.0361 /
    0.0202 at t = 1 (spreads 2.4e-4 / 7.8e-4 / 1.6e-4)."""
    study = load_study(STUDIES / "taylor_green_path_quick.toml", output=tmp_path / "tg")
    result = run_study(study, progress=False)
    assert not result.failed
    row = convergence_from_study(result.combined).iloc[0]
    assert row["verdict"] == PASS, row["reason"]
    assert 1.3 <= row["order"] <= 2.5  # a jump above 2.5 would be as suspicious as a drop
    assert row["verdict_members"] == ("PASS", "PASS", "PASS")  # dt x 0.99, 1, 1.01


def _run(case, **options):
    case = load_case(case)
    return run_case(case, RunConfig.build(case, threads=1, **options))


def test_hydrostatic_pressure_floor_is_compressibility():
    """The interior pressure error of the held column does not fall with resolution at Ma 0.1
    (measured 2026-12-16, t = 4, Antuono: 0.0019 / 0.0019 / 0.0024 at resolution 10 / 14 / 20):
    a weakly-compressible floor. Theory: the compressibility error is O(Ma^2), so halving the
    Mach number must divide it by about 4; the bound 3 leaves 25 % for the spatial part.
    Measured ratio 10.0 at resolution 14 (0.0019 against 0.00019)."""
    fixed = dict(scheme="5", viscosity="none", diffusion="antuono", integrator="symplectic", t_end=4.0,
                 n_outputs=4, resolution=14)
    e = {m: float(_run("hydrostatic", mach=m, **fixed)["pressure_error_l2_interior"][-1]) for m in (0.1, 0.05)}
    assert e[0.1] / e[0.05] >= 3.0, e
    assert e[0.1] < 0.01  # the lecture's claim: Antuono holds the state (the case's expectation)


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "measured 2026-12-16: the inviscid drop's period error stays at 0.4-0.8 % over resolutions 8-28 "
    "(scheme 5 + MC, symplectic, Ma 0.1) and is unchanged at Ma 0.05 (0.61 %): neither O(h) nor "
    "O(Ma^2); the source of the floor is not identified"))
def test_inviscid_drop_period_converges():
    """Theory: the SPH error at a free surface is O(h) (kernel truncation; Colagrossi, Antuono &
    Le Touze 2009), so the period error against the ellipse ODE should fall at order >= 0.8 over
    resolutions 8-16 (a factor 2)."""
    res = [8, 12, 16]
    fixed = dict(scheme="5", viscosity="none", diffusion="molteni-colagrossi", integrator="symplectic",
                 t_end=5.0, n_outputs=100)
    err = [float(_run("oscillating-drop", resolution=r, **fixed)["period_error"]) for r in res]
    fit = observed_order(1.0 / np.array(res, float), np.array(err), range_values=np.array(res, float),
                         fit_range=(8, 16))
    verdict, reason = fit_verdict(fit, expected_order=1.0)
    assert verdict == PASS, (err, reason)


def test_standing_wave_decay_ratio_trends():
    """The lecture: MG dissipates the right amount up to mu O(h), so |ratio - 1| must fall at
    order >= 1 - 0.2 (the ratio against the exact linearised initial-value solution, energy fit
    with the compressive energy counted); Morris dissipates about half for this potential flow,
    so its ratio must settle (shrinking increments) below 0.7. Re 100, scheme 5, symplectic,
    t = 4. Measured 2026-12-16 at resolution 12 / 16 / 20: MG 0.795 / 0.908 / 0.950 (order of
    |ratio - 1| 2.8, 2.7), Morris 0.467 / 0.520 / 0.547."""
    res = [12, 17, 24]  # a factor 2: a verdict needs it (12 is the coarsest: 6 particles over the depth)
    fixed = dict(scheme="5", re=100.0, integrator="symplectic", t_end=4.0, n_outputs=80)
    ratio = {v: [float(_run("standing-wave", viscosity=v, resolution=r, **fixed)["decay_rate_ratio"]) for r in res]
             for v in ("mg", "morris")}
    mg_error = np.abs(1.0 - np.array(ratio["mg"]))
    fit = observed_order(1.0 / np.array(res, float), mg_error, range_values=np.array(res, float), fit_range=(12, 24))
    verdict, reason = fit_verdict(fit, expected_order=1.0)
    assert verdict == PASS, (ratio, reason)
    morris = ratio["morris"]
    assert abs(morris[2] - morris[1]) < abs(morris[1] - morris[0]), morris  # settling
    assert all(m < 0.7 * g for m, g in zip(morris, ratio["mg"])), ratio
