"""The drop's period and semi-axis estimators, proven on the exact ellipse ODE sampled as a run
samples it (outputs ``t_end / n_outputs`` apart, t = 0 included).

Tolerance 1e-4 of the period: the claims judge period errors of 1e-3 and above, so the
estimator must be an order of magnitude below them; the cubic spline of the sampled series is
O(dt^4) (~1e-7 measured at dt = 0.1)."""
from __future__ import annotations

import numpy as np
import pytest

from sphverify.cases.oscillating_drop import time_rms, upward_crossing_period
from sphverify.references import oscillating_drop as ode

PERIOD = ode.period(1.0)  # A0 = Omega = 1
ESTIMATOR_TOLERANCE = 1e-4


def _sampled(t_end, n_outputs, radius=1.0):
    t = np.linspace(0.0, t_end, n_outputs + 1)
    a, _ = ode.trajectory(t_end, a0_rate=1.0, omega=1.0, radius=radius)(t)
    return t, a


@pytest.mark.parametrize("t_end, n_outputs", [(5.0, 100), (10.0, 100), (10.0, 50), (15.0, 150)])
def test_period_estimator_scores_the_exact_solution(t_end, n_outputs):
    # the sampling of the drop studies (5 and 10 time units, 10-20 outputs per unit)
    t, a = _sampled(t_end, n_outputs)
    assert abs(upward_crossing_period(t, a) / PERIOD - 1.0) <= ESTIMATOR_TOLERANCE


def test_period_estimator_is_unbiased_for_a_drop_that_does_not_start_at_R():
    # A clipped lattice starts with a(0) != R (+1.6 % at resolution 8). The ODE's period depends
    # on A0 / Omega only, so the exact motion of a drop of radius 1.016 has the same period: the
    # crossings of its own a(0) time it to 1e-4, the crossings of a = R (the former estimator)
    # are shifted by a phase and miss it by far more (measured 1.6e-3 here; bound 1e-3).
    t, a = _sampled(10.0, 100, radius=1.016)
    assert ode.period(1.0, radius=1.016) == pytest.approx(PERIOD, rel=1e-9)
    assert abs(upward_crossing_period(t, a) / PERIOD - 1.0) <= ESTIMATOR_TOLERANCE
    assert abs(upward_crossing_period(t, a, level=1.0) / PERIOD - 1.0) > 1e-3


def test_period_estimator_needs_a_full_period():
    t, a = _sampled(0.9 * PERIOD, 50)
    assert np.isnan(upward_crossing_period(t, a))


def test_time_rms_is_the_l2_norm_in_time():
    # e = sin(t) over whole periods: RMS 1/sqrt(2) (trapezoidal rule exact to O(dt^2): 1e-4 at dt 0.01)
    t = np.linspace(0.0, 4 * np.pi, 1257)
    assert time_rms(t, np.sin(t)) == pytest.approx(2**-0.5, abs=1e-4)
    assert time_rms(t, np.zeros_like(t)) == 0.0
