"""The weakly-compressible Taylor-Green reference (sphverify.references.taylor_green_compressible):
its equations against the exact solution, its own convergence, the O(Ma^2) law of the model
error, and the case metrics built on it."""
from __future__ import annotations

import math

import numpy as np
import pytest

import sphverify.references.taylor_green_compressible as wc
from sphverify.cases.taylor_green import CASE, relative_l1

RE = 100.0


def _points(n=2000, seed=1):
    return np.random.default_rng(seed).random((n, 2))


def _exact_rates(sol):
    """Spectral velocity and density rates of the initial state, on the collocation grid."""
    s0 = sol.state(0.0)
    rates = sol._rhs(s0)
    return [sol._backward(f) for f in rates]


@pytest.mark.parametrize("mach", [0.3, 0.1, 0.03])
def test_initial_rates_are_the_incompressible_ones_to_order_mach_squared(mach):
    # Push the exact solution through the reference's right-hand side: at t = 0 the velocity
    # rate of the incompressible vortex is b u (b = -8 pi^2 / Re); the weakly-compressible
    # one differs by -grad p (1/rho - 1) and nu lap u (1/rho - 1), |1/rho - 1| <= |p| / c^2
    # <= Ma^2 / 2, so |du/dt - b u| <= (|grad p| + nu |lap u|) Ma^2 / 2 <= (pi + 0.08) Ma^2 / 2
    # (theory); a sign error in any term would be O(1).
    sol = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, mach, modes=16))
    drho, du, dv = _exact_rates(sol)
    n = sol.n
    x = np.arange(n) / n
    X, Y = np.meshgrid(x, x, indexing="ij")
    k = 2 * math.pi
    b = CASE.decay_rate(RE)
    u, v = -np.cos(k * X) * np.sin(k * Y), np.sin(k * X) * np.cos(k * Y)
    err = max(np.abs(du - b * u).max(), np.abs(dv - b * v).max())
    assert err <= (math.pi + 0.08) * mach**2 / 2
    # continuity: div u = 0 exactly, so d rho / dt = -u . grad rho = -(u . grad p) / c^2 (linear EOS)
    px = 0.25 * 2 * k * np.sin(2 * k * X)
    py = 0.25 * 2 * k * np.sin(2 * k * Y)
    assert np.abs(drho - (-(u * px + v * py) * mach**2)).max() < 1e-12


def test_reference_starts_at_the_exact_solution_and_metric_scores_it_exact():
    pos = _points()
    ue = CASE.exact_velocity(pos, 0.0, RE)
    uwc = CASE.compressible_velocity(pos, 0.0, RE, 0.1)
    assert np.abs(uwc - ue).max() < 1e-13  # trigonometric interpolation of the initial modes
    assert relative_l1(ue, ue, ue) == 0.0
    # the same metric on the reference itself: zero discretisation error for the flow it defines
    later = CASE.compressible_velocity(pos, 0.3, RE, 0.1)
    assert relative_l1(later, CASE.compressible_velocity(pos, 0.3, RE, 0.1), ue) == 0.0


def test_reference_converges_in_modes_and_time_step(monkeypatch):
    # Ma 0.2 (few acoustic steps), t = 0.3: 48 modes at CFL 0.25 against 64 modes at CFL 0.125;
    # measured 1.4e-8 of U at Ma 0.1, t = 1 (48 / 0.25 against 96 / 0.125); bound 1e-7 (the
    # RK4 time error dominates, 16x smaller per halving)
    pos = _points(500)
    coarse = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=48)).velocity(pos, 0.3)
    monkeypatch.setattr(wc, "CFL", 0.125)
    fine = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=64)).velocity(pos, 0.3)
    assert np.abs(coarse - fine).max() < 1e-7


def test_model_error_is_order_mach_squared():
    # The low-Mach expansion: the slow (vortical) part of the weakly-compressible flow differs
    # from the incompressible one at O(Ma^2). Its amplitude on the exact mode (a projection, so
    # the acoustic waves, orthogonal to it, do not enter) must fall 4x when Ma halves: measured
    # 3.99 at t = 0.4 and 4.0 at t = 1 for Ma 0.1 -> 0.05; 3 % band for the O(Ma^4) remainder
    # at Ma 0.2 -> 0.1. The L1 error at one instant also carries the acoustic waves, whose
    # phase at fixed t depends on c0 = U / Ma, so it is not a clean Ma^2 probe.
    n = 64
    x = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, x, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    t = 0.4
    ue = CASE.exact_velocity(pos, t, RE)
    amp = []
    for ma in (0.2, 0.1):
        u = CASE.compressible_velocity(pos, t, RE, ma)
        amp.append(np.sum(u * ue) / np.sum(ue * ue) - 1.0)
        assert relative_l1(u, ue, ue) > 1e-4  # the model error is there (1e-3 at Ma 0.1, t = 1)
    assert amp[1] > 0  # the weakly-compressible vortex decays more slowly (measured)
    assert amp[0] / amp[1] == pytest.approx(4.0, rel=0.03)


def test_requests_in_any_order_give_the_same_state():
    pos = _points(300)
    sol = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2))
    late = sol.velocity(pos, 0.25)
    early = sol.velocity(pos, 0.1)
    fresh = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2))
    assert np.array_equal(fresh.velocity(pos, 0.1), early)
    assert np.array_equal(fresh.velocity(pos, 0.25), late)


def test_unresolved_reference_escalates_its_modes(monkeypatch):
    # 16 modes keep shells up to 5, whose coefficients are about 1e-5 of the largest at t = 0.2:
    # the reference must refuse them and move up until the outermost shell is below tolerance
    pos = _points(300)
    with pytest.raises(wc.Unresolved, match="use more modes"):
        wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=16)).velocity(pos, 0.2)
    monkeypatch.setattr(wc, "MODES", 16)
    wc.solution.cache_clear()
    try:
        got = wc.reference_velocity(RE, 0.2, "linear", pos, 0.2)
    finally:
        wc.solution.cache_clear()
    want = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=48)).velocity(pos, 0.2)
    assert np.abs(got - want).max() < 1e-7


@pytest.mark.parametrize("field, value, match", [
    ("mach", 0.0, "mach"), ("mach", 0.5, "mach"), ("re", -1.0, "re"), ("eos", "ideal", "eos"),
    ("modes", 15, "modes"),
])
def test_bad_parameters_are_refused(field, value, match):
    kwargs = dict(re=RE, mach=0.1, eos="linear", modes=32)
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        wc.WeaklyCompressibleTaylorGreen(**kwargs)


def test_tait_reference_matches_linear_to_order_mach_squared():
    # The Tait EOS differs from the linear one by p'(rho) = c^2 (rho/rho0)^6 = c^2 (1 + O(Ma^2)):
    # the two flows differ by O(Ma^2) times the model error, i.e. O(Ma^4) (measured 0.22 Ma^4
    # at Ma 0.2, t = 0.3; bound Ma^4)
    pos = _points(500)
    lin = CASE.compressible_velocity(pos, 0.3, RE, 0.2, "linear")
    tait = CASE.compressible_velocity(pos, 0.3, RE, 0.2, "tait")
    d = np.abs(lin - tait).max()
    assert 0 < d < 0.2**4


def test_case_metrics_score_the_reference_flow_as_exact_discretisation():
    # Push the weakly-compressible flow itself through the case's metrics: a particle set
    # carrying u_wc has zero discretisation error, and its velocity error is exactly the
    # compressibility error (the same formula and normalisation).
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    config = RunConfig.build(CASE, resolution=16, t_end=0.1, n_outputs=1, threads=1, mach=0.2)
    sim = build_simulation(CASE, config)
    t = 0.15
    sim.state.vel[:] = CASE.compressible_velocity(sim.state.pos, t, config.re, config.mach, config.eos)
    m = CASE.metrics(sim, t, config)
    assert m["discretisation_error_l1"] == 0.0
    assert m["compressibility_error_l1"] == m["velocity_error_l1"] > 1e-4


def test_disk_snapshots_resume_bitwise(tmp_path, monkeypatch):
    # Another process (a fresh Solution) resumes from the snapshots on disk instead of marching
    # from t = 0, with bitwise the same result; a corrupt file is ignored.
    monkeypatch.setenv("SPHVERIFY_CACHE_DIR", str(tmp_path))
    flow = wc.WeaklyCompressibleTaylorGreen(RE, 0.2)
    pos = _points(200)
    first = wc.Solution(flow)
    assert first._latest[0] == 0
    want_late, want_early = first.velocity(pos, 0.3), first.velocity(pos, 0.05)
    files = list((tmp_path / "references").glob("*.npz"))
    assert len(files) == 1
    again = wc.Solution(flow)
    assert again._latest[0] >= wc.DISK_EVERY  # resumed, not from t = 0
    assert np.array_equal(again.velocity(pos, 0.3), want_late)
    assert np.array_equal(again.velocity(pos, 0.05), want_early)
    files[0].write_bytes(b"not a numpy file")
    broken = wc.Solution(flow)
    assert broken._latest[0] == 0
    assert np.array_equal(broken.velocity(pos, 0.3), want_late)


def test_a_reference_too_long_to_compute_is_refused_before_any_work():
    # Ma 1e-4 to t = 1 is 1.9e6 reference steps (its step is proportional to Ma), past the
    # documented limit: check_cost refuses it before any work, naming the option, the way out
    # and the override; --reference none or --allow-large accepts it
    from sphverify.config import MAX_REFERENCE_STEPS, ConfigError, RunConfig, check_cost

    config = RunConfig.build(CASE, resolution=12, mach=1e-4, t_end=0.5)
    with pytest.raises(ConfigError, match=r"--mach: .*reference.*--reference none.*--allow-large"):
        check_cost(CASE, config)
    check_cost(CASE, config, allow_large=True)
    check_cost(CASE, RunConfig.build(CASE, resolution=12, mach=1e-4, t_end=0.5, reference="none"))
    # the study's Ma 0.05 path to t = 1 is far inside the limit
    assert 1.0 / wc.base_step(RE, 0.05) < MAX_REFERENCE_STEPS / 10
