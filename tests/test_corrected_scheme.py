"""The corrected scheme (docs/corrected_scheme.md): its terms are the consistency operators,
its operators are exact where theory says so, its switches do what they say, and switching it
off leaves the lecture's schemes as they were.

Tolerances: round-off bounds are 1e-12 of the largest magnitude of the term (the two loops sum
the same pair terms in the same order up to the placement of the factor ``V_j``, a few
thousand ulps at most, as in tests/test_operator_equivalence.py); exactness bounds for
polynomial fields are 1e-9 relative (the solve of the 2x2 correction matrix on a lattice
perturbed by 0.15 dx loses at most a few digits to its condition number, measured < 5).
"""
import numpy as np
import pytest

from solver import (CorrectedLaplacianViscosity, DeltaPlusShifting, IteratedShifting, LinearEOS, Particles,
                    Simulation, WendlandC2)
from solver import pairloop
from solver.physics import ALL_SCHEMES, SCHEMES
from sphverify import consistency as cs
from sphverify.config import ConfigError, RunConfig

KERNEL = WendlandC2()
RES, HDX = 20, 2.0
RTOL = 1e-12


def _pset(name="box", perturbation=0.15):
    return cs.make_set(name, "perturbed" if perturbation else "lattice", RES, HDX, KERNEL, perturbation, seed=7)


def _fields(pos):
    x, y = pos[:, 0], pos[:, 1]
    k = 2 * np.pi
    vel = np.column_stack([np.sin(k * x) * np.cos(k * y) + 0.3 * y, 0.5 * np.cos(k * x) + x * y])
    rho = 1.0 + 0.01 * np.sin(k * x) * np.cos(0.5 * k * y)
    return vel, rho


def _simulation(pset, vel=None, rho=None, viscosity=None, **kw):
    v0, r0 = _fields(pset.pos)
    vel = v0 if vel is None else vel
    rho = r0 if rho is None else rho
    return Simulation(particles=Particles(pos=pset.pos, vel=vel, rho=rho, volume=pset.vol), box=pset.box,
                      h=pset.h, scheme="corrected", kernel=KERNEL, eos=LinearEOS(c0=10.0, rho0=1.0),
                      viscosity=viscosity, threads=1, skin=0.0, **kw)


def _operators(sim, f, u):
    pos, vel, rho, vol, mass, p, _ = sim.pair_inputs(sim.state)
    mod = cs.operators_module(KERNEL)
    par = cs.kernel_parameters(KERNEL, sim.h)
    n = sim.n
    out = dict(corr=np.empty((n, 2, 2)), grad_u=np.empty((n, 2, 2)), grad_f=np.empty((n, 2)), div=np.empty(n),
               lap=np.empty((n, 2)))
    mod.corrected_operators(pos, vol, mass, rho, np.ascontiguousarray(f), np.ascontiguousarray(u), sim.nbr,
                            sim.count, sim.lengths, par, n, out["corr"], out["grad_u"], out["grad_f"], out["div"],
                            out["lap"])
    return out


def _rhs(sim, vel=None, p=None):
    """The corrected right-hand side (pre-pass and pair loop) on the state, inputs replaced,
    through the solver's public helpers (solver.pairloop)."""
    terms = pairloop.pair_terms(sim, vel=vel, p=p)
    corr, grad_u, _ = pairloop.correction_terms(sim, vel=vel)
    return terms.acc, terms.dq, corr, grad_u


def _close(a, b, rtol=RTOL):
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= rtol * scale, np.abs(a - b).max() / scale


@pytest.mark.parametrize("set_name", ("box", "slab"))
def test_corrected_terms_equal_the_consistency_operators(set_name):
    sim = _simulation(_pset(set_name), viscosity=CorrectedLaplacianViscosity(mu=0.7))
    pos, vel, rho, vol, mass, p, _ = sim.pair_inputs(sim.state)
    ops = _operators(sim, p, vel)
    acc, _, corr, grad_u = _rhs(sim, vel=np.zeros_like(vel))
    _close(corr, ops["corr"])
    _close(acc, -ops["grad_f"] / rho[:, None])
    acc, dq, _, grad_u = _rhs(sim, p=np.zeros_like(p))
    _close(grad_u, ops["grad_u"])
    _close(dq, -rho * ops["div"])
    _close(acc, 0.7 * (vol / mass)[:, None] * ops["lap"])
    assert np.abs(ops["lap"]).max() > 1.0  # a non-trivial term was compared


def test_corrected_gradient_and_divergence_are_exact_for_linear_fields_on_a_perturbed_set():
    """First-order consistency on any particle set (the disc: no periodic image, its free
    surface included)."""
    pset = _pset("disc")
    sim = _simulation(pset)
    pos = sim.state.pos
    f = 2.0 + 3.0 * pos[:, 0] - 1.5 * pos[:, 1]
    A = np.array([[0.4, -1.2], [0.7, 0.9]])
    u = pos @ A.T
    ops = _operators(sim, f, u)
    _close(ops["grad_f"], np.broadcast_to([3.0, -1.5], ops["grad_f"].shape), 1e-9)
    _close(ops["grad_u"], np.broadcast_to(A, ops["grad_u"].shape), 1e-9)
    _close(ops["div"], np.full(sim.n, np.trace(A)), 1e-9)
    # the Laplacian of a linear field is zero (the correction removes it on any set)
    assert np.abs(ops["lap"]).max() <= 1e-9 * np.abs(u).max() / sim.h**2


def test_corrected_laplacian_is_exact_for_quadratic_fields_on_the_lattice_whatever_eta():
    """On a square lattice N_i is isotropic, so the normalised sum is exact for quadratics; the
    plain Morris sum is not (its eta bias alone is 1.6 % for Wendland C2, docs/schemes.md)."""
    pset = cs.make_set("disc", "lattice", RES, HDX, KERNEL, 0.0)
    sim = _simulation(pset)
    x, y = sim.state.pos.T
    interior = np.hypot(x, y) < cs.DISC_RADIUS - KERNEL.radius(sim.h) - sim.dx
    u = np.column_stack([x * x + 0.5 * x * y, 2.0 * y * y - x * y])  # lap u = (2, 4)
    ops = _operators(sim, np.zeros(sim.n), u)
    _close(ops["lap"][interior], np.broadcast_to([2.0, 4.0], (interior.sum(), 2)), 1e-9)


def test_linear_momentum_is_conserved_to_round_off_with_the_projection_only():
    """The corrected pair terms are not antisymmetric: sum m u drifts at truncation level
    without the projection and stays at round-off with it (bound: 1e-13 of sum m |u|, as for
    the lecture's schemes in tests/test_schemes.py), shifting with Taylor correction included."""
    drift = {}
    for projection in (False, True):
        sim = _simulation(_pset("box", 0.05), viscosity=CorrectedLaplacianViscosity(mu=0.01),
                          shifting=IteratedShifting(iterations=2), momentum_projection=projection)
        m = sim.mass
        P0 = m @ sim.state.vel
        scale = float(np.sum(m * np.hypot(*sim.state.vel.T)))
        for _ in range(10):
            sim.step()
        drift[projection] = float(np.abs(m @ sim.state.vel - P0).max() / scale)
    assert drift[True] < 1e-13, drift
    assert drift[False] > 1e-9, drift


def test_taylor_correction_carries_a_linear_field_to_the_new_positions():
    """After a shift the corrected velocity is the linear field at the new position (first-order
    Taylor expansion, exact for it); without the correction it stays the old value."""
    pset = _pset("box", 0.1)
    vel = np.column_stack([0.3 + 0 * pset.pos[:, 0], -0.2 + 0 * pset.pos[:, 0]])
    for correct in (True, False):
        sim = _simulation(pset, vel=vel, shifting=IteratedShifting(iterations=3, correct=correct))
        # a linear field on the shifted particle (periodic box: linear in the minimum image
        # sense only near the centre, so compare the interior)
        x0 = sim.state.pos.copy()
        A = np.array([[0.5, -0.3], [0.2, 0.1]])
        sim.state.vel = vel + (x0 - 0.5) @ A.T
        sim._shift()
        moved = np.hypot(*(sim.state.pos - x0).T)
        inner = np.all(np.abs(x0 - 0.5) < 0.25, axis=1) & (moved > 1e-4 * sim.dx)
        assert inner.sum() > 10
        expected = vel + (sim.state.pos - 0.5) @ A.T
        err = np.abs(sim.state.vel[inner] - expected[inner]).max()
        if correct:
            assert err < 1e-9, err
        else:
            assert err > 1e-3 * moved[inner].max(), err


def test_the_lecture_schemes_are_untouched():
    """Schemes 1-5 stay the lecture's: not in SCHEMES' studies, no corrected bindings (their
    generated modules and numbers unchanged), no kernel correction or projection accepted."""
    assert "corrected" in ALL_SCHEMES and "corrected" not in SCHEMES
    pset = _pset("box")
    v, r = _fields(pset.pos)
    sim = Simulation(particles=Particles(pos=pset.pos, vel=v, rho=r, volume=pset.vol), box=pset.box, h=pset.h,
                     scheme="5", kernel=KERNEL, eos=LinearEOS(c0=10.0, rho0=1.0), threads=1,
                     shifting=DeltaPlusShifting())
    assert not sim._corrected_loop
    assert "HAS_KERNEL_CORRECTION" not in sim.bindings and "HAS_LAPLACIAN_CORRECTION" not in sim.bindings
    with pytest.raises(ValueError, match="kernel_correction"):
        Simulation(particles=Particles(pos=pset.pos, vel=v, rho=r, volume=pset.vol), box=pset.box, h=pset.h,
                   scheme="5", kernel=KERNEL, eos=LinearEOS(c0=10.0, rho0=1.0), kernel_correction=True)
    from sphverify.cases import load_case

    case = load_case("taylor-green")
    for name in ("kernel_correction", "momentum_projection"):
        with pytest.raises(ConfigError, match="corrected scheme only"):
            RunConfig.build(case, scheme="5", **{name: "on"})
    with pytest.raises(ConfigError, match="shift-correction"):
        RunConfig.build(case, scheme="corrected", shift_correction="on")


def test_switches_reach_the_simulation():
    """Each ingredient of the corrected scheme is its own run option (the ablation study's axes)."""
    from sphverify.cases import load_case
    from sphverify.runner import build_simulation

    case = load_case("taylor-green")
    base = dict(scheme="corrected", viscosity="corrected", shifting="ipst", resolution=12, threads=1)
    sim = build_simulation(case, RunConfig.build(case, **base))
    assert sim.kernel_correction and sim.momentum_projection and sim.shifting.correct
    assert sim.bindings["HAS_LAPLACIAN_CORRECTION"] and sim.shifting.iterations == 3
    off = build_simulation(case, RunConfig.build(case, **base, kernel_correction="off", momentum_projection="off",
                                                 shift_correction="off", shift_iterations=1))
    assert not (off.kernel_correction or off.momentum_projection or off.shifting.correct)
    assert off.shifting.iterations == 1 and not off.bindings["HAS_KERNEL_CORRECTION"]
    assert off.shifting.tolerance == 0.0 and off.viscosity.order == 2 and not off._deconvolve_laplacian
    assert off.shifting.every == 1
    on = build_simulation(case, RunConfig.build(case, **base, shift_tolerance=0.002, laplacian_order=4,
                                                shift_every=4))
    assert on.shifting.tolerance == 0.002 and on.viscosity.order == 4 and on._deconvolve_laplacian
    assert on.shifting.every == 4
    x0 = on.state.pos.copy()
    for k in range(4):  # the lattice is disordered by the flow; the shift runs after step 4 only
        on.step()
        assert (getattr(on, "last_shift_iterations", None) is not None) == (k == 3)
    with pytest.raises(ConfigError, match="shift-every"):
        RunConfig.build(case, scheme="corrected", shifting="delta-plus", shift_every=2)
    assert np.abs(on.state.pos - x0).max() > 0
    with pytest.raises(ConfigError, match="laplacian-order"):
        RunConfig.build(case, scheme="corrected", viscosity="mg", laplacian_order=4)
    with pytest.raises(ConfigError, match="shift-tolerance"):
        RunConfig.build(case, scheme="corrected", shifting="delta-plus", shift_tolerance=0.002)


def test_shifting_to_a_tolerance_leaves_a_perfect_lattice_untouched():
    """A perfect periodic lattice is uniform: with a tolerance the iteration stops before its
    first displacement (a round-off one), so nothing moves and nothing is Taylor-corrected;
    the fixed count applies the round-off shift. A perturbed set is still shifted."""
    pset = _pset("box", 0.0)
    moved = {}
    for tol in (0.0, 1e-6):
        sim = _simulation(pset, viscosity=CorrectedLaplacianViscosity(mu=0.01),
                          shifting=IteratedShifting(iterations=3, tolerance=tol))
        x0, u0, q0 = sim.state.pos.copy(), sim.state.vel.copy(), sim.state.q.copy()
        sim._shift()
        moved[tol] = (sim.last_shift_iterations, np.abs(sim.state.pos - x0).max())
        if tol:
            assert sim.last_shift_iterations == 0
            assert np.array_equal(sim.state.pos, x0) and np.array_equal(sim.state.vel, u0)
            assert np.array_equal(sim.state.q, q0)
    assert moved[0.0][0] == 3 and moved[0.0][1] < 1e-12 * sim.dx, moved
    sim = _simulation(_pset("box", 0.1), shifting=IteratedShifting(iterations=3, tolerance=1e-6))
    x0 = sim.state.pos.copy()
    sim._shift()
    assert sim.last_shift_iterations >= 1 and np.abs(sim.state.pos - x0).max() > 1e-4 * sim.dx


def test_fourth_order_laplacian_removes_the_leading_smoothing_error():
    """On the lattice the corrected Laplacian of a Fourier mode is ``-k^2 (1 - c (kh)^2 + ...)``;
    ``order=4`` subtracts ``c h^2 lap^2 u`` with ``c`` from the kernel's moments, so the
    relative error of the mode's decay rate falls from O((kh)^2) to O((kh)^4): measured 2.2e-2
    -> 6.6e-4 (quintic spline h/dx 1.2, res 25), here (Wendland C2, h/dx 2, res 20, kh = 0.89)
    5.4e-2 -> 3.8e-3. The factor predicts the plain operator's error (5.5e-2) to 10 %."""
    pset = _pset("box", 0.0)
    k = 2 * np.pi
    x, y = pset.pos.T
    vel = np.column_stack([-np.cos(k * x) * np.sin(k * y), np.sin(k * x) * np.cos(k * y)])
    err = {}
    for order in (2, 4):
        sim = _simulation(pset, vel=vel, rho=np.ones(len(x)),
                          viscosity=CorrectedLaplacianViscosity(mu=0.1, order=order))
        acc, u = sim.derivatives(sim.state).acc, sim.state.vel  # (the state is in cell order)
        rate = float(np.sum(acc * u) / np.sum(u * u)) / 0.1
        err[order] = rate / (-2 * k * k) - 1
        if order == 4:
            ch2 = sim._deconvolution_ch2
    assert abs(err[2] + ch2 * 2 * k * k) < 0.1 * abs(err[2]), (err, ch2)
    assert abs(err[4]) < 0.1 * abs(err[2]), err


def test_second_order_taylor_correction_uses_the_exact_hessian_of_a_quadratic_on_the_lattice():
    """``taylor_order=2`` adds ``dr^T H dr / 2`` with ``H`` the corrected gradient of the
    corrected gradient: exact for a quadratic field on the lattice (interior of the periodic box,
    where the field is smooth). On a perturbed set the corrected gradient of a quadratic is
    itself in error by O(h disorder |H|), which dominates the shift's second-order remainder:
    there the second-order term lowers the error after a shift, measured 6.1e-6 -> 3.6e-6."""
    quad = lambda c: np.column_stack([c[:, 0] ** 2 - 0.5 * c[:, 0] * c[:, 1], 0.3 * c[:, 1] ** 2 + c[:, 0]])  # noqa: E731
    sim = _simulation(_pset("box", 0.0), shifting=IteratedShifting(iterations=3, taylor_order=2))
    c = sim.state.pos - 0.5
    sim.state.vel = quad(c)
    hess = sim.shift_hessians(sim.shift_gradients())
    inner = np.all(np.abs(c) < 0.5 - 2 * KERNEL.radius(sim.h), axis=1)  # two supports from the seam
    _close(hess[0][inner], np.broadcast_to([[2.0, -0.5], [-0.5, 0.0]], (inner.sum(), 2, 2)), 1e-9)
    _close(hess[1][inner], np.broadcast_to([[0.0, 0.0], [0.0, 0.6]], (inner.sum(), 2, 2)), 1e-9)
    err = {}
    for order in (1, 2):
        sim = _simulation(_pset("box", 0.1), shifting=IteratedShifting(iterations=3, taylor_order=order))
        x0 = sim.state.pos.copy()
        sim.state.vel = quad(x0 - 0.5)
        sim._shift()
        inner = np.all(np.abs(x0 - 0.5) < 0.25, axis=1)
        err[order] = np.abs(sim.state.vel[inner] - quad(sim.state.pos - 0.5)[inner]).max()
    assert err[2] < 0.8 * err[1], err
