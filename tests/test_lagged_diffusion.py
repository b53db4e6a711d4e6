"""The lagged Antuono gradient (LaggedAntuonoDiffusion, ``--diffusion antuono-lagged``): the
gradient the force loop accumulates is the pre-pass's gradient of the same state, and a run
with it stays close to the exact-gradient run."""
import numpy as np

from solver import pairloop
from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import build_simulation


def _sim(diffusion, **kw):
    case = load_case("taylor-green")
    cfg = RunConfig.build(case, resolution=20, hdx=1.5, threads=1, diffusion=diffusion, perturbation=0.1,
                          shifting="delta-plus", cfl=2.0, **kw)
    return case, cfg, build_simulation(case, cfg)


def test_the_force_loop_accumulates_the_pre_pass_gradient():
    _, _, sim = _sim("antuono-lagged")
    for _ in range(3):
        sim.step()
    sim.derivatives(sim.state)  # leaves the gradient of this state in _grad_rho_lagged
    lagged = sim._grad_rho_lagged.copy()
    exact = pairloop.renormalised_gradient(sim)
    # the same sums in another association order: round-off (1e-12 of the gradient's scale)
    np.testing.assert_allclose(lagged, exact, rtol=0, atol=1e-12 * np.abs(exact).max())


def test_a_lagged_run_stays_close_to_the_exact_gradient_run():
    out = {}
    for diffusion in ("antuono", "antuono-lagged"):
        case, cfg, sim = _sim(diffusion)
        for _ in range(50):  # t = 0.75
            sim.step()
        out[diffusion] = case.metrics(sim, sim.time, cfg)["velocity_error_l1"]
    # the lag changes an O(h^2) correction at O(dt), here at CFL 2: measured +5.3 % of L1
    # (0.0359 -> 0.0378; res 40 to t = 2: 0.0275 -> 0.0292, +6.3 %); bound 10 % (a regression
    # bound from these measurements, not a theoretical one)
    assert abs(out["antuono-lagged"] - out["antuono"]) < 0.10 * out["antuono"], out
