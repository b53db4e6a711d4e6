"""Observed orders at production resolution (`make verify`): the same claims as
``tests/test_orders.py`` on the longer studies. Where the solver does not reach the theory the
test asserts the theory and is a strict xfail with the measured numbers (an honest FAIL that
turns the suite red the day it starts to pass); the free-surface thesis on the drop is a claim
of its own (drop.period.fixed-hdx and drop.period.path, sphverify.claims)."""
from pathlib import Path

import numpy as np
import pytest

from sphverify.convergence import PASS, convergence_from_study, fit_verdict, observed_order
from sphverify.sweep import load_study, run_study

from tests.test_orders import _run

STUDIES = Path(__file__).resolve().parent.parent / "studies"
pytestmark = pytest.mark.verify


@pytest.fixture(scope="module")
def taylor_green_paths(tmp_path_factory):
    study = load_study(STUDIES / "taylor_green_path.toml", output=tmp_path_factory.mktemp("tgp"))
    result = run_study(study, progress=False)
    assert not result.failed
    return convergence_from_study(result.combined).set_index("path")


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "measured 2026-12-16 (res 16/24/32/48/64, t = 1): L1 0.056 / 0.031 / 0.021 / 0.018 / 0.018 along "
    "h ~ dx^0.75, order 0.85: a floor of 0.018 from res 32 that neither dt/2 (< 1 %) nor the path removes"))
def test_taylor_green_converges_along_h_dx075_at_production_resolution(taylor_green_paths):
    """Quinlan et al. 2006: O(dx^1.5) along h ~ dx^0.75 (the study's expected order 1.5)."""
    assert taylor_green_paths.loc["h ~ dx^0.75", "verdict"] == PASS


def test_taylor_green_stalls_at_fixed_hdx2(taylor_green_paths):
    """Quinlan et al. 2006: O(h^2) at fixed h/dx until the dx/h floor (claim tg.fixed-hdx-floor).
    Measured 2026-12-16: L1 0.056 / 0.029 / 0.022 / 0.012 / 0.0098 at res 16-64, local orders
    1.6, 0.96, 1.5, 0.70: the finest below half of 2, the floor."""
    assert taylor_green_paths.loc["h/dx 2", "verdict"] == PASS


def test_taylor_green_paths_have_a_computed_verdict(taylor_green_paths):
    """Whatever the outcome, both paths are judged (five points over a factor 4)."""
    assert set(taylor_green_paths["verdict"]) <= {"PASS", "FAIL"}
    # the order claim fits all five points; the floor claim (tg.fixed-hdx-floor) is judged on the
    # local orders of all five (four of them) and fits only the range before its floor
    assert taylor_green_paths.loc["h ~ dx^0.75", "n_used"] == 5
    assert len(taylor_green_paths.loc["h/dx 2", "local_orders"]) == 4


@pytest.fixture(scope="module")
def drop_thesis(tmp_path_factory):
    study = load_study(STUDIES / "drop_thesis.toml", output=tmp_path_factory.mktemp("drop"))
    result = run_study(study, progress=False)
    assert not result.failed
    return convergence_from_study(result.combined).set_index("path")


def test_drop_period_stalls_at_fixed_hdx_and_converges_along_the_growing_hdx_path(drop_thesis):
    """The free-surface thesis on the drop (claims drop.period.fixed-hdx and drop.period.path;
    scheme 5 + MC, symplectic, Ma 0.1, t = 10, period from crossings of the run's own a(0)).
    Measured 2026-12-19, signed period error: h/dx 1.5 -0.33 / -0.42 / -0.44 / -0.37 % (res
    8/12/16/24: a floor); h/dx 2 +0.60 / +0.30 / +0.16 / +0.043 % (still converging: no floor
    above 4e-4); h/dx = 1.5 (res/8)^0.25 -0.33 / -0.028 / +0.011 / +0.045 / +0.031 % (res
    8-32, order 1.24 over the path, below the Mach part ~1e-3 from res 12 on)."""
    assert drop_thesis.loc["h/dx 1.5", "verdict"] == PASS
    assert drop_thesis.loc["h ~ dx^0.75", "verdict"] == PASS
    # h/dx 2 keeps converging through res 24: no floor to see in this range
    assert drop_thesis.loc["h/dx 2", "verdict"] == "INCONCLUSIVE"


def test_wave_decay_rate_stalls_at_fixed_hdx_and_converges_along_the_growing_hdx_path(tmp_path):
    """The same thesis on the standing wave (claims wave.decay.fixed-hdx and wave.decay.path; MG,
    Re 100, t = 4). Measured 2026-12-19, elevation-fit decay rate / exact: h/dx 1.5 0.948 /
    0.987 / 1.002 / 1.013 / 1.016 / 1.019 (res 20-120: a floor near +1.9 %), h/dx 2 1.027 /
    1.050 / 1.045 / 1.038 (res 20-60: +3.8 %), h/dx = 1.5 (res/20)^0.25 0.948 / 1.071 / 1.069 /
    1.038 / 1.026 / 1.005 (order 1.27)."""
    study = load_study(STUDIES / "wave_thesis.toml", output=tmp_path / "wave")
    result = run_study(study, progress=False)
    assert not result.failed
    table = convergence_from_study(result.combined).set_index("path")
    assert table.loc["h/dx 1.5", "verdict"] == PASS
    assert table.loc["h/dx 2", "verdict"] == PASS
    assert table.loc["h ~ dx^0.75", "verdict"] == PASS


def test_hydrostatic_pressure_floor_is_compressibility_at_resolution_20():
    """O(Ma^2): halving Ma divides the interior pressure error by about 4 (bound 3). Measured
    2026-12-16 at res 20, t = 4: 0.0024 against 0.00029 (8.4)."""
    fixed = dict(scheme="5", viscosity="none", diffusion="antuono", integrator="symplectic", t_end=4.0,
                 n_outputs=4, resolution=20)
    e = {m: float(_run("hydrostatic", mach=m, **fixed)["pressure_error_l2_interior"][-1]) for m in (0.1, 0.05)}
    assert e[0.1] / e[0.05] >= 3.0, e


def _order_study_fixed():
    """The [fixed] options of studies/taylor_green_order.toml (one source for the path)."""
    import tomllib

    with open(STUDIES / "taylor_green_order.toml", "rb") as f:
        fixed = tomllib.load(f)["fixed"]
    fixed.pop("threads", None)  # _run sets one thread itself
    return fixed


@pytest.fixture(scope="module")
def corrected_scheme_path():
    res = [25, 35, 50, 100]
    runs = {r: _run("taylor-green", resolution=r, **_order_study_fixed()) for r in res}
    return res, runs


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=(
    "measured 2026-12-16 (t = 1, Ma 0.1): discretisation error 0.00404 / 0.00072 / 0.00042 / 0.00034 at res "
    "25 / 35 / 50 / 100, order 1.60 < 1.8: after the lattice reconnection at t ~ 0.2 the error stays at "
    "3-6e-4 at res 100 (acoustic dispersion of the corrected gradient, -0.24 (kh)^2; docs/corrected_scheme.md §6)"))
def test_corrected_scheme_discretisation_error_is_second_order(corrected_scheme_path):
    """Negi & Ramachandran 2022: second order of the corrected WCSPH at fixed h/dx; the claim is
    on the error against the weakly-compressible flow (the velocity error has the O(Ma^2) floor)."""
    res, runs = corrected_scheme_path
    err = [float(runs[r]["discretisation_error_l1"][-1]) for r in res]
    fit = observed_order(1.0 / np.array(res, float), np.array(err), range_values=np.array(res, float),
                         fit_range=(25, 100))
    assert fit_verdict(fit, expected_order=2.0)[0] == PASS, err


def test_corrected_scheme_velocity_error_sits_on_the_compressibility_floor(corrected_scheme_path):
    """At res 100 the velocity error is the weakly-compressible flow's own: |E - C| <= D is the
    triangle inequality, so what this asserts is that D is small against C there (measured
    D / C = 0.34 at t = 1) and that C is the theory's O(Ma^2) number (1.00e-3 at Ma 0.1, t = 1,
    the reference's, the same at every resolution up to the particle quadrature: measured spread
    0.02 %, bound 0.2 %)."""
    res, runs = corrected_scheme_path
    c = [float(runs[r]["compressibility_error_l1"][-1]) for r in res]
    assert max(c) / min(c) - 1 < 2e-3, c
    assert c[-1] == pytest.approx(1.0e-3, rel=0.01)
    final = runs[100]
    assert float(final["discretisation_error_l1"][-1]) < 0.5 * c[-1]
