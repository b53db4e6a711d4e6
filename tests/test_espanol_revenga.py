"""The Espanol & Revenga (2003) viscous term in its transport-velocity form (Adami, Hu & Adams
2013, eq. 8; docs/schemes.md, section 6): a registry viscosity whose pair function needs the
pair's volumes and densities, bound into the one pair loop like any other.

``m_i a_i = sum_j (V_i^2 + V_j^2) eta_ij [r_ij . grad_i W_ij / (r^2 + eta^2)] u_ij``,
``eta_ij = 2 eta_i eta_j / (eta_i + eta_j)``, ``eta_i = mu rho_i / rho0``.
"""
import numpy as np
import pytest

from solver import LinearEOS, MorrisViscosity, Particles, Simulation, WendlandC2, registry
from solver.neighbours import Box, neighbour_list
from solver.pairloop import pair_terms
from solver.physics import EspanolRevengaViscosity
from sphverify import consistency as cs
from sphverify.consistency.operators import viscous_operator_arrays

KERNEL = WendlandC2()
NAME = "espanol-revenga"


def test_registry_entry_declares_what_the_pair_needs():
    e = registry.viscosities[NAME]
    assert e.cls is EspanolRevengaViscosity and e.is_physical_viscosity and not e.conserves_angular_momentum
    # the per-pair data beyond the Morris pair: volumes, densities and rho0 (the loop passes them)
    assert {"V_i", "V_j", "rho_i", "rho_j", "rho0"} <= set(e.signature("viscous_pair"))
    assert registry.entry_of(EspanolRevengaViscosity(mu=0.1)).name == NAME


def _operator(name, pset, u, eta2_factor=cs.ETA2_FACTOR):
    """The registry viscosity ``name``'s sum on the set (the consistency study's operator)."""
    nb = neighbour_list(pset.pos, KERNEL.radius(pset.h), pset.box, 64)
    par = cs.kernel_parameters(KERNEL, pset.h, eta2_factor)
    return viscous_operator_arrays(KERNEL, name, pset.pos, pset.vol, pset.vol * 1.0, u, nb,
                                   pset.box.periodic_lengths(), par)


def _interior_error(name, resolution, hdx):
    pset = cs.make_set("box", "lattice", resolution, hdx, KERNEL, 0.0)
    x, y = pset.pos[:, 0], pset.pos[:, 1]
    field = next(f for f in cs.VECTOR_FIELDS if f.name == "u-even")
    out = _operator(name, pset, field.value(x, y)[:, None, :].copy(), eta2_factor=0.0)
    return float(np.sqrt(np.mean(np.sum((out[:, 0] - field.lap(x, y)) ** 2, axis=1))))


def test_interior_order_on_the_lattice_is_two_like_morris():
    """On a lattice of equal volumes and ``rho = rho0`` the pair is Morris's (the volume
    weight ``(V_i^2 + V_j^2)/(V_i V_j)`` is 2, ``eta_ij = mu``): with ``eta = 0`` (the
    regularisation's bias is a floor of 1.6 % of lap u, docs/schemes.md section 6) the interior
    RMS error of ``lap u`` (u-even of the consistency study) falls as h^2 at fixed h/dx, the
    kernel's smoothing error, until the lattice's dx/h floor. Measured at h/dx 3, resolutions
    20, 40, 80: errors 6.40, 1.70, 0.434, local orders 1.92 and 1.97, equal to Morris's to
    round-off (at h/dx 2 the floor already bends the finest pair to 1.77). Asserted as the
    consistency claims do (local order of the finest pair), with 0.1 (the claims table allows
    0.3 for Morris's row)."""
    res = np.array([20, 40, 80])
    er = np.array([_interior_error(NAME, r, 3.0) for r in res])
    mo = np.array([_interior_error("morris", r, 3.0) for r in res])
    np.testing.assert_allclose(er, mo, rtol=1e-10)
    local = np.log(er[1] / er[2]) / np.log(2.0)
    assert abs(local - 2.0) < 0.1, local
    assert er[0] > er[1] > er[2]


def _scattered_set(n=14, seed=5):
    """A periodic set with unequal volumes (+-20 %) and densities (+-5 %): the case where the
    form differs from Morris."""
    rng = np.random.default_rng(seed)
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = (np.column_stack([X.ravel(), Y.ravel()]) + rng.uniform(-0.2 * dx, 0.2 * dx, (n * n, 2))) % 1.0
    vol = dx * dx * rng.uniform(0.8, 1.2, n * n)
    rho = rng.uniform(0.95, 1.05, n * n)
    return pos, vol, rho, 1.5 * dx


def _simulation(viscosity, vel, pos, vol, rho, h):
    return Simulation(particles=Particles(pos=pos, vel=vel, rho=rho, volume=vol),
                      box=Box((0.0, 0.0), (1.0, 1.0), (True, True)), h=h, scheme="5", kernel=KERNEL,
                      eos=LinearEOS(c0=10.0, rho0=1.0), viscosity=viscosity, threads=1, skin=0.0)


def test_momentum_is_conserved_to_round_off_on_unequal_volumes():
    """``m_i a_i = sum_j F_ij`` with ``F_ij = -F_ji`` (the weight, ``eta_ij`` and
    ``r_ij . grad_i W_ij`` are symmetric, ``u_ij`` antisymmetric): ``sum_i m_i a_i = 0`` up to
    the round-off of the per-pair products, measured 1.4e-17 of ``sum_i |m_i a_i|`` (bound
    1e-14). On this set it differs from Morris by 3.9 % of the largest acceleration."""
    pos, vol, rho, h = _scattered_set()
    rng = np.random.default_rng(1)
    vel = rng.normal(size=pos.shape)
    sim = _simulation(EspanolRevengaViscosity(mu=0.3), vel, pos, vol, rho, h)
    terms = pair_terms(sim, p=np.zeros(sim.n))  # no pressure: the viscous force alone
    m = sim.mass[:, None]
    force = m * terms.acc
    assert np.abs(force.sum(0)).max() <= 1e-14 * np.abs(force).sum()
    # and it is not Morris here (the test would not tell them apart otherwise)
    morris = pair_terms(_simulation(MorrisViscosity(mu=0.3), vel, pos, vol, rho, h), p=np.zeros(sim.n)).acc
    assert np.abs(terms.acc - morris).max() > 1e-2 * np.abs(morris).max()


def test_power_is_the_pairwise_dissipation_on_unequal_volumes():
    """The viscous power the loop reports, ``-sum_i m_i u_i . a_i``, is (pairwise
    antisymmetry) ``-(1/2) sum_ij (V_i^2 + V_j^2) eta_ij s_ij |u_ij|^2 >= 0`` with
    ``s_ij = r_ij . grad_i W_ij / (r^2 + eta^2) <= 0``: the same number summed over pairs in
    numpy, to round-off (measured: equal to the last bit on four seeds, while a 1e-7 change of
    ``eta_ij`` shows as 5e-8; bound 1e-12)."""
    pos, vol, rho, h = _scattered_set(seed=9)
    x, y = pos[:, 0], pos[:, 1]
    vel = np.column_stack([np.sin(2 * np.pi * y), 0.5 * np.cos(2 * np.pi * x)])
    mu = 0.3
    sim = _simulation(EspanolRevengaViscosity(mu=mu), vel, pos, vol, rho, h)
    terms = pair_terms(sim, p=np.zeros(sim.n))
    pos, vel_all, rho_all, vol_all, _, _, _ = sim.pair_inputs(sim.state)  # the solver's (sorted) order
    nbr, count = neighbour_list(pos, KERNEL.radius(h), sim.box, 64)
    i = np.repeat(np.arange(sim.n), count)
    j = np.concatenate([nbr[k, :count[k]] for k in range(sim.n)])
    d = pos[i] - pos[j]
    d -= np.round(d)  # periodic unit box
    r2 = np.einsum("ia,ia->i", d, d)
    keep = r2 < KERNEL.radius(h) ** 2
    i, j, d, r2 = i[keep], j[keep], d[keep], r2[keep]
    F = KERNEL.grad_factor(np.sqrt(r2), h)
    s = F * r2 / (r2 + 0.01 * h * h)
    eta_ij = 2 * (mu * rho_all[i]) * (mu * rho_all[j]) / (mu * rho_all[i] + mu * rho_all[j])
    du = vel_all[i] - vel_all[j]
    dissipation = -0.5 * np.sum((vol_all[i] ** 2 + vol_all[j] ** 2) * eta_ij * s * np.einsum("ia,ia->i", du, du))
    assert dissipation > 0
    assert abs(terms.visc_power.sum() - dissipation) <= 1e-12 * dissipation


def _disc_power(name, resolution, field):
    pset = cs.make_set("disc", "lattice", resolution, 2.0, KERNEL, 0.0)
    x, y = pset.pos[:, 0], pset.pos[:, 1]
    u = {"u-rotation": np.column_stack([-y, x]), "u-strain": np.column_stack([x, -y])}[field][:, None, :].copy()
    out = _operator(name, pset, u)
    return float(-np.sum(pset.vol * np.einsum("ia,ia->i", u[:, 0], out[:, 0])))  # mu = rho0 = 1


@pytest.mark.parametrize("field", ["u-rotation", "u-strain"])
def test_disc_power_against_morris_theory(field):
    """On the unit disc (free surface), a Morris-type term dissipates ``mu int |grad u|^2 = 2 pi``
    in the limit (docs/schemes.md, section 6), for the rigid rotation (-y, x) (where MG and the
    physical ``2 mu D:D`` give 0) and the strain (x, -y) (half of 2 D:D). The lattice set has
    equal volumes, so the power equals Morris's to round-off. Below the limit: the eta^2 bias
    ``delta`` (1.6 %) and the surface layer's O(h) deficit; measured 1 - P / 2 pi = 7.3 % at
    resolution 20 and 4.7 % at 40 (h/dx 2), so ``(deficit - delta)`` falls by 1.84 when h
    halves: first order asserted as a factor in (1.6, 2.4)."""
    from sphverify.consistency.study import eta_bias

    delta = eta_bias(KERNEL)
    deficit = []
    for res in (20, 40):
        p = _disc_power(NAME, res, field)
        np.testing.assert_allclose(p, _disc_power("morris", res, field), rtol=1e-12)
        deficit.append(1.0 - p / (2.0 * np.pi))
    assert 0.0 < deficit[1] < deficit[0] < 0.1, deficit
    assert 1.6 < (deficit[0] - delta) / (deficit[1] - delta) < 2.4, deficit


def test_a_solver_run_decays_a_shear_wave_at_the_viscous_rate():
    """``Simulation(viscosity=EspanolRevengaViscosity(mu))`` on a periodic lattice with the
    shear wave ``u = U sin(k y)``: the Navier-Stokes solution decays as ``exp(-nu k^2 t)``,
    so the kinetic energy as ``exp(-2 nu k^2 t)``. Resolution 20, h/dx 1.5, scheme 5, c0 10,
    nu = 0.05, t = 0.05 (14 RK4 steps, KE falls by 17.4 %): measured rate / (2 nu k^2) = 0.969,
    the eta bias (1.6 %) plus the kernel's O((kh)^2) smoothing at kh = 0.47; bound 5 %. The
    viscous energy the solver integrates closes the budget: KE(0) - KE(t) = E_visc(t), measured
    to 7e-7 of the loss (the time integration of the power; the flow is solenoidal, so no
    acoustic energy to speak of); bound 1e-5."""
    n, mu, U = 20, 0.05, 0.1
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    k = 2 * np.pi
    vel = np.column_stack([U * np.sin(k * pos[:, 1]), np.zeros(n * n)])
    sim = _simulation(EspanolRevengaViscosity(mu=mu), vel, pos, np.full(n * n, dx * dx), np.ones(n * n), 1.5 * dx)

    def kinetic(s):
        return 0.5 * float(np.sum(s.mass * np.einsum("ia,ia->i", s.state.vel, s.state.vel)))

    ke0 = kinetic(sim)
    t_end = 0.05
    sim.run(t_end, n_outputs=1)
    ke1 = kinetic(sim)
    rate = -np.log(ke1 / ke0) / sim.time
    assert abs(rate / (2 * mu * k * k) - 1.0) < 0.05, rate / (2 * mu * k * k)
    assert abs((ke0 - ke1) - sim.state.e_visc) < 1e-5 * (ke0 - ke1)


def test_consistency_study_has_its_rows():
    """The study's operator list and viscous powers carry the term (``sets.VISCOSITIES``),
    evaluated by its registry pair function; on the study's equal-volume sets its errors and
    its eta = 0 errors equal Morris's (round-off, 1e-10 relative)."""
    assert NAME in cs.VISCOSITIES and cs.OPERATORS[NAME] == ("vector", "lap u")
    assert f"{NAME}-eta0" in cs.ALL_OPERATORS
    ev = cs.evaluate_configuration("disc", "lattice", 20, 2.0, KERNEL, with_eta0=True)
    for op in (NAME, f"{NAME}-eta0"):
        ref = op.replace(NAME, "morris")
        np.testing.assert_allclose(ev.errors[(op, "u-strain")], ev.errors[(ref, "u-strain")], rtol=1e-10)
    assert ev.integrated[("power", NAME, "u-rotation")] == pytest.approx(ev.integrated[("power", "morris", "u-rotation")],
                                                                         rel=1e-12)
