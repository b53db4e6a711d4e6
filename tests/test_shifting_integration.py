"""Shifting inside the symplectic step: two right-hand sides per step, and the step's last
evaluation is at the final (shifted) positions, so it is a valid first kick for the next step."""
import numpy as np

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import build_simulation


def test_symplectic_with_shifting_evaluates_two_rhs_per_step_at_the_final_positions():
    case = load_case("taylor-green")
    # inviscid: the acceleration depends on positions and density only, not on the velocity
    # the last evaluation sees (the predicted one), so it must equal a fresh evaluation
    cfg = RunConfig.build(case, resolution=20, hdx=1.5, threads=1, integrator="symplectic", cfl=1.0,
                          shifting="delta-plus", viscosity="none", perturbation=0.1)
    sim = build_simulation(case, cfg)
    sim.step()
    before = sim.n_rhs
    for _ in range(10):
        sim.step()
    assert sim.n_rhs - before == 20
    cached = sim._integrator_cache["d"]
    fresh = sim.derivatives(sim.state)
    scale = np.abs(fresh.acc).max()
    # round-off only (a neighbour list rebuilt at the same positions may order pairs differently)
    np.testing.assert_allclose(cached.acc, fresh.acc, rtol=0, atol=1e-12 * scale)
    # (dq is not compared: it depends on the velocity, and the last evaluation sees the
    # predicted end-of-step velocity by design, shifted or not)
