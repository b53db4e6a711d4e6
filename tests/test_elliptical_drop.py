"""The elliptical drop's exact solution, checked against two independent forms of it, and
scored exact through the case's own metrics."""
import math

import numpy as np
from scipy.integrate import solve_ivp

from sphverify.cases import load_case
from sphverify.cases.elliptical_drop import time_to_semi_axis
from sphverify.cases.oscillating_drop import drop_particles
from sphverify.config import RunConfig
from sphverify.external.score import ParticleFrame


def test_semi_axis_matches_the_energy_quadrature():
    """t(a) by quadrature of the energy integral A^2 (a^2 + R^4/a^2) = 2 A0^2 R^2 against the
    ODE's dense output: both are 1e-11-accurate, so 1e-9 leaves room for neither to be wrong."""
    case = load_case("elliptical-drop")
    for t in (0.1, 0.4, 0.76, 1.5):
        a = case.exact(t)[0]
        assert abs(time_to_semi_axis(a) - t) < 1e-9, t


def test_semi_axes_match_pysph_s_form_of_the_ode():
    """PySPH's elliptical_drop example: dA/dt = A^2 (a^4 - 1)/(a^4 + 1), da/dt = -a A (R = 1,
    A > 0 compressing x), integrated here independently (rtol 1e-12)."""
    case = load_case("elliptical-drop")

    def rhs(_t, y):
        big_a, a = y
        return [big_a**2 * (a**4 - 1) / (a**4 + 1), -a * big_a]

    ts = np.array([0.2, 0.5, 0.76])
    sol = solve_ivp(rhs, (0, 0.76), [1.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=ts)
    for k, t in enumerate(ts):
        a, b, strain, centre = case.exact(t)
        assert abs(a - sol.y[1, k]) < 1e-9 and abs(strain - sol.y[0, k]) < 1e-9
        assert abs(a * b - 1.0) < 1e-14
        # the energy is conserved: A^2 (a^2 + b^2) = 2 A0^2 R^2
        assert abs(strain**2 * (a**2 + b**2) - 2.0) < 1e-9
    # PySPH's own check numbers: at t = 0.0076 s with A0 = 100 1/s the semi-major axis is ~2 R
    assert 1.9 < case.exact(0.76)[1] < 2.0


def test_the_exact_flow_scores_exact_through_the_case_metrics():
    case = load_case("elliptical-drop")
    config = RunConfig.build(case, resolution=20, t_end=0.76)
    for layout in ("lattice", "rings"):
        pos0, vol, _ = drop_particles(20, 1.0, layout)
        for t in (0.0, 0.3, 0.76):
            pos = case.exact_positions(pos0, t)
            vel, p = case.exact_fields(pos, t)
            frame = ParticleFrame(pos, vel, np.ones(len(pos)), vol, p, vol, 0.0, t)
            m = case.metrics(frame, t, config)
            # the moment ratio of a layout symmetric under x <-> y moved by the flow map is exact
            assert m["semi_axis_error"] < 1e-12, (layout, t, m)
            assert m["velocity_error_l1"] == 0.0 and m["pressure_error_l1"] == 0.0
            assert abs(m["kinetic_energy_ratio"] - 1.0) < 1e-14


def test_a_wrong_flow_is_seen():
    """The metrics can fail: the drop at rest (no stretch) at t = 0.76 is 0.49 R off in a."""
    case = load_case("elliptical-drop")
    config = RunConfig.build(case, resolution=20)
    pos, vol, _ = drop_particles(20, 1.0, "lattice")
    vel, p = case.exact_fields(pos, 0.0)
    m = case.metrics(ParticleFrame(pos, vel, np.ones(len(pos)), vol, p, vol, 0.0, 0.76), 0.76, config)
    assert math.isclose(m["semi_axis_error"], 1.0 - case.exact(0.76)[0], rel_tol=1e-6)
    assert m["semi_axis_error"] > 0.4 and m["velocity_error_l1"] > 0.3
