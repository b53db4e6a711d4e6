"""The "Checks" of docs/schemes.md: signs, conservation of momenta, energy drift order."""
import numpy as np
import pytest

from solver import (
    SCHEMES,
    Box,
    LinearEOS,
    MonaghanGingoldViscosity,
    MorrisViscosity,
    Particles,
    Simulation,
)
from solver.pairloop import kernel_sums
from tests.conftest import disc_blob

ALL_SCHEMES = list(SCHEMES)


def make_sim(scheme="5", viscosity=None, integrator="symplectic", **kw):
    particles, box, dx, eos = disc_blob()
    return Simulation(particles=particles, box=box, h=1.5 * dx, scheme=scheme, eos=eos,
                      viscosity=viscosity, integrator=integrator, **kw)


def momenta(sim):
    y, m = sim.state, sim.mass
    P = (m[:, None] * y.vel).sum(0)
    L = float(np.sum(m * (y.pos[:, 0] * y.vel[:, 1] - y.pos[:, 1] * y.vel[:, 0])))
    scale = float(np.sum(m * np.hypot(*y.vel.T)))
    return P, L, scale


def kernel_sum(sim, pos, weight):
    return kernel_sums(sim, weight, pos=pos)


def test_scheme4_volume_rate_is_the_time_derivative_of_the_volume_estimator():
    """dV_i/dt = -V_i^2 sum_j u_ij . grad_i W_ij is d/dt (1 / sum_j W_ij) (the slide's sign is
    wrong). Central difference with eps = 1e-5: truncation error ~eps^2 |V'''| ~ 1e-10."""
    sim = make_sim("4", skin=0.0)
    y = sim.state
    d = sim.derivatives(y)
    eps = 1e-5
    v_plus = 1.0 / kernel_sum(sim, y.pos + eps * y.vel, np.ones(sim.n))
    v_minus = 1.0 / kernel_sum(sim, y.pos - eps * y.vel, np.ones(sim.n))
    fd = (v_plus - v_minus) / (2 * eps)
    assert np.allclose(d.dq, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())
    # and the opposite sign (the slide's) is far off
    assert not np.allclose(-d.dq, fd, rtol=1e-2)


def test_continuity_is_the_time_derivative_of_the_summation_density():
    """Scheme 2: drho_i/dt = sum_j m_j u_ij . grad_i W_ij is d/dt sum_j m_j W_ij."""
    sim = make_sim("2", skin=0.0)
    y = sim.state
    d = sim.derivatives(y)
    eps = 1e-5
    fd = (kernel_sum(sim, y.pos + eps * y.vel, sim.mass) - kernel_sum(sim, y.pos - eps * y.vel, sim.mass)) / (2 * eps)
    assert np.allclose(d.dq, fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())


def test_compression_raises_density():
    """Sign check of scheme 5's continuity: a converging flow u = -x has div u < 0, drho/dt > 0."""
    particles, box, dx, eos = disc_blob(jitter=0.0)
    particles.vel[:] = -particles.pos
    sim = Simulation(particles=particles, box=box, h=1.5 * dx, scheme="5", eos=eos)
    d = sim.derivatives(sim.state)
    inner = np.hypot(*sim.state.pos.T) < 0.6
    # rho div u = -2 rho inside, to the O(h^2) interpolation error
    assert np.allclose(d.dq[inner], 2.0 * sim.state.q[inner], rtol=0.02)


@pytest.mark.parametrize("scheme", ALL_SCHEMES)
@pytest.mark.parametrize("integrator", ["rk4", "symplectic"])
def test_linear_momentum_is_conserved_to_round_off(scheme, integrator):
    """Pairwise antisymmetric forces: sum m du/dt = 0 in every stage of both integrators.
    Bound: 1e-13 of sum m |u| (20 steps of ~1e-16 relative round-off per pair sum)."""
    sim = make_sim(scheme, MonaghanGingoldViscosity(mu=0.02), integrator)
    P0, _, scale = momenta(sim)
    for _ in range(20):
        sim.step()
    P1, _, _ = momenta(sim)
    assert np.all(np.abs(P1 - P0) < 1e-13 * scale)


@pytest.mark.parametrize("scheme", ALL_SCHEMES)
def test_angular_momentum_conserved_by_symplectic_inviscid_and_mg(scheme):
    """Central pairwise forces and position Verlet: sum m r x u conserved to round-off."""
    for visc in (None, MonaghanGingoldViscosity(mu=0.02)):
        sim = make_sim(scheme, visc, "symplectic")
        _, L0, scale = momenta(sim)
        for _ in range(20):
            sim.step()
        _, L1, _ = momenta(sim)
        assert abs(L1 - L0) < 1e-13 * scale, (visc, L1 - L0)


def _angular_drift(scheme, integrator, visc, dt, t_end):
    sim = make_sim(scheme, visc, integrator, dt=dt)
    _, L0, scale = momenta(sim)
    while sim.time < t_end - 1e-12:
        sim.step()
    return abs(momenta(sim)[1] - L0) / scale


def test_angular_momentum_drifts_at_fourth_order_with_rk4():
    """RK4 is not symplectic: the drift of L is its truncation error, O(dt^4). Halving dt twice
    must cut it by 2^4 = 16 each time; accept >= 10 (pre-asymptotic slack)."""
    dt0 = 0.004
    drifts = [_angular_drift("5", "rk4", None, dt0 / 2**k, 0.08) for k in range(3)]
    assert drifts[0] > 1e-13  # measurable, not round-off
    assert drifts[0] / drifts[1] > 10 and drifts[1] / drifts[2] > 10, drifts


def test_morris_does_not_conserve_angular_momentum():
    """Morris' viscous force is along u_ij, not r_ij: L changes by far more than round-off."""
    morris = _angular_drift("5", "symplectic", MorrisViscosity(mu=0.05), 0.002, 0.04)
    mg = _angular_drift("5", "symplectic", MonaghanGingoldViscosity(mu=0.05), 0.002, 0.04)
    assert mg < 1e-13
    assert morris > 1e6 * max(mg, 1e-16) and morris > 1e-8


def _energy_drift(scheme, integrator, dt, t_end=0.1):
    sim = make_sim(scheme, None, integrator, dt=dt)
    d0 = sim.diagnostics()
    e0 = d0["kinetic_energy"] + d0["internal_energy"]
    while sim.time < t_end - 1e-12:
        sim.step()
    d = sim.diagnostics()
    return abs(d["kinetic_energy"] + d["internal_energy"] - e0) / e0


@pytest.mark.parametrize("integrator,order", [("rk4", 4), ("symplectic", 2)])
@pytest.mark.parametrize("scheme", [s for s in ALL_SCHEMES if s != "4bis"])
def test_energy_drift_converges_at_the_integrator_order(scheme, integrator, order):
    """Inviscid, no diffusion: E_k + E_c is a semi-discrete invariant, so its drift is the
    integrator's error and must fall at least at the integrator's order. Measured on this blob
    (dt, dt/2, dt/4): RK4 4.2-5.0 (energy error superconverges), symplectic 2.0-3.05; the
    observed order from dt/2 -> dt/4 must be >= nominal - 0.3."""
    dt = {"rk4": 0.005, "symplectic": 0.002}[integrator]
    e1 = _energy_drift(scheme, integrator, dt)
    e2 = _energy_drift(scheme, integrator, dt / 2)
    observed = np.log2(e1 / e2)
    assert observed > order - 0.3, (e1, e2, observed)


def test_scheme_4bis_energy_error_is_semi_discrete():
    """4bis takes its pressure from the Shepard density, which is not the density m/V whose
    internal energy the volume momentum equation conserves; its energy error is therefore a
    spatial one and does not shrink with dt (measured: 4.3e-4 at dt = 0.01, 0.005, 0.0025)."""
    e1 = _energy_drift("4bis", "rk4", 0.005)
    e2 = _energy_drift("4bis", "rk4", 0.0025)
    assert e1 > 1e-5 and abs(np.log2(e1 / e2)) < 0.5


def _lattice_block(n, dx, field):
    g = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    return pos, field(pos)


@pytest.mark.parametrize("visc_cls,field,expected", [
    # u = (y^2, 0): lap u = (2, 0), div u = 0
    (MonaghanGingoldViscosity, lambda p: np.column_stack([p[:, 1] ** 2, 0 * p[:, 0]]), (2.0, 0.0)),
    # u = (x^2, 0): lap u = (2, 0), grad div u = (2, 0): MG -> mu (2 + 2*2) = 6 mu
    (MonaghanGingoldViscosity, lambda p: np.column_stack([p[:, 0] ** 2, 0 * p[:, 0]]), (6.0, 0.0)),
    # Morris tends to mu lap u only: 2 mu for both fields
    (MorrisViscosity, lambda p: np.column_stack([p[:, 0] ** 2, 0 * p[:, 0]]), (2.0, 0.0)),
    (MorrisViscosity, lambda p: np.column_stack([p[:, 1] ** 2, 0 * p[:, 0]]), (2.0, 0.0)),
])
def test_viscous_operators_on_quadratic_fields(visc_cls, field, expected):
    """Inside a lattice: MG -> mu lap u + 2 mu grad div u, Morris -> mu lap u. For a quadratic
    field the continuous kernel approximation is exact; what remains is the dx/h floor of the
    lattice sum and the eta^2 = 0.01 h^2 regularisation, which at h/dx = 2 weakens the nearest
    neighbours' weight by eta^2 / dx^2 = 4 %. Measured: MG on y^2 5.2 % low, on x^2 and Morris
    below 3 %; bound 7 % (the measured floor plus margin; it does not shrink at fixed h/dx)."""
    mu = 0.1
    n, dx = 30, 1.0 / 30
    pos, vel = _lattice_block(n, dx, field)
    eos = LinearEOS(c0=10.0)
    particles = Particles(pos=pos, vel=vel, rho=1.0, volume=dx * dx)
    sim = Simulation(particles=particles, box=Box((0.0, 0.0), (1.0, 1.0), (False, False)), h=2 * dx,
                     scheme="5", eos=eos, viscosity=visc_cls(mu=mu))
    d = sim.derivatives(sim.state)
    p = sim.state.pos
    inner = np.all((p > 0.3) & (p < 0.7), axis=1)
    acc = d.acc[inner]  # p = 0 everywhere: only the viscous term acts
    assert np.allclose(acc[:, 0], mu * expected[0], rtol=0.07)
    assert np.allclose(acc[:, 1], mu * expected[1], atol=0.07 * mu * max(expected))
