"""Every Taylor-Green and hydrostatic metric scores exact on the exact solution.

The exact state is pushed through the case's own ``setup``, ``metrics`` and ``summary`` (the
code the runs use, not a copy): errors must be 0 to round-off and ratios 1 to round-off. The
standing wave and the drop have their own tests (``test_case_metrics.py``).
"""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import build_simulation

TG = load_case("taylor-green")
HYDRO = load_case("hydrostatic")


def _exact_tg_sim(config, t):
    """A Taylor-Green simulation whose state is the exact solution at time t (positions are
    the lattice: the metric compares at particle positions, so any positions will do)."""
    sim = build_simulation(TG, config)
    pos = sim.state.pos
    p_exact = TG.exact_pressure(pos, t, config.re)
    rho = sim.eos.density(p_exact)
    state = SimpleNamespace(pos=pos, vel=TG.exact_velocity(pos, t, config.re), q=rho)
    return SimpleNamespace(state=state, fields=lambda y: (y.q, sim.mass / y.q, sim.eos.pressure(y.q)))


@pytest.mark.parametrize("re, reference", [(100.0, "weakly-compressible"), (1000.0, "none")])
def test_taylor_green_metrics_score_exact(re, reference):
    # at Re 1000 the weakly-compressible reference needs 108 modes to t = 1 (25 s): not what this
    # test is about (tests/test_compressible_reference.py is), so that run leaves it out
    config = RunConfig.build(TG, resolution=16, hdx=1.5, re=re, t_end=1.0, threads=1, reference=reference)
    times = np.linspace(0.0, 1.0, 11)
    series = {"velocity_error_l1": [], "pressure_error_l1": [], "max_speed": []}
    for t in times:
        sim = _exact_tg_sim(config, t)
        m = TG.metrics(sim, t, config)
        series["velocity_error_l1"].append(m["velocity_error_l1"])
        series["pressure_error_l1"].append(m["pressure_error_l1"])
        # the runner records max |u| of the state; the exact one is U e^{bt}
        series["max_speed"].append(float(np.max(np.hypot(*sim.state.vel.T))))
    assert max(series["velocity_error_l1"]) < 1e-14
    # the pressure goes through the EOS and its inverse: round-off of c0^2 (rho - rho0) ~ 1e-13
    assert max(series["pressure_error_l1"]) < 1e-12
    s = TG.summary(times, {k: np.array(v) for k, v in series.items()}, config)
    # the lattice's maximum speed is below U (no particle sits exactly at a maximum), but by the
    # same factor at every time, so the fitted rate is exact
    assert s["decay_rate_ratio"] == pytest.approx(1.0, abs=1e-9)
    assert s["decay_rate_exact"] == pytest.approx(-8 * math.pi**2 / re, rel=1e-15)
    assert ("discretisation_error_l1" in m) == (reference != "none")


def test_taylor_green_metric_detects_an_error():
    """The same metric on a perturbed velocity is not zero: 1 % of noise gives ~1 % error."""
    config = RunConfig.build(TG, resolution=16, hdx=1.5, t_end=1.0, threads=1)
    sim = _exact_tg_sim(config, 0.3)
    sim.state.vel = sim.state.vel * 1.01
    assert TG.metrics(sim, 0.3, config)["velocity_error_l1"] == pytest.approx(0.01, rel=1e-9)


def test_hydrostatic_metrics_score_exact():
    """The weakly-compressible hydrostatic state at the initial particle positions: every
    pressure error 0, no displacement, no drift; its incompressible limit differs by O(Ma^2)."""
    config = RunConfig.build(HYDRO, resolution=12, hdx=1.5, t_end=1.0, threads=1)
    sim = build_simulation(HYDRO, config)
    setup = sim.setup
    pos0 = setup.particles.pos
    h_surface = setup.attrs["surface_height_reference"]
    p_exact = HYDRO.reference_pressure(pos0[:, 1], config, h_surface)
    fake = SimpleNamespace(current_fields=lambda: {"pos": pos0.copy(), "pressure": p_exact}, radius=sim.radius)
    m = HYDRO.metrics(fake, 0.0, config)
    for name in ("pressure_error_l2_interior", "pressure_error_l2_surface_layer", "pressure_error_l2_wall_layer",
                 "pressure_error_linf", "max_displacement", "surface_drift"):
        assert abs(m[name]) < 1e-14, (name, m[name])
    # rho0 g (H - y) against the exponential profile: relative difference ~ g H / (2 c0^2) = Ma^2 / 2
    assert 0 < m["pressure_error_l2_interior_incompressible"] < config.mach**2
    s = HYDRO.summary(np.array([0.0, 1.0]), {"pressure_error_l2_interior": np.zeros(2), "max_displacement": np.zeros(2),
                                             "kinetic_energy": np.zeros(2)}, config)
    assert s["final_pressure_error_l2_interior"] == 0 and s["max_kinetic_energy"] == 0
