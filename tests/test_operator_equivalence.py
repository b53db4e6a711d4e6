"""The consistency study's operators are the solver's right-hand side, term by term.

``solver.operators_template`` (what ``sphverify consistency`` evaluates) and
``solver.rhs_template`` (what a run integrates) call the same ``solver.physics`` pair
functions with the same parameter record. This test evaluates the compiled right-hand side of
real ``Simulation`` objects on perturbed particle sets (periodic, and a slab with two free
surfaces) and the consistency operators on the same arrays, and asserts agreement to round-off
for each scheme's momentum and continuity/volume terms, MG, Morris, the renormalised density
gradient and both diffusion terms. The builds used here are the ones the rest of the suite
compiles anyway (no extra specialisation).

Tolerance: 1e-12 of the largest magnitude of the term, i.e. a few thousand ulps: the two loops
sum the same pair terms in the same order, but the consistency operators scale by ``-rho_i``
(or ``1/rho_i``) after the sum and the right-hand side before it.
"""
import numpy as np
import pytest

from solver import (AntuonoDiffusion, LinearEOS, MolteniColagrossiDiffusion, MonaghanGingoldViscosity,
                    MorrisViscosity, Particles, Simulation, WendlandC2)
from solver.pairloop import pair_terms
from solver.params import P_DIFF_COEF
from sphverify import consistency as cs

RTOL = 1e-12
KERNEL = WendlandC2()
RES, HDX = 20, 1.5


def _particle_set(name):
    return cs.make_set(name, "perturbed", RES, HDX, KERNEL, 0.15, seed=7)


def _simulation(pset, scheme, viscosity=None, diffusion=None):
    x, y = pset.pos[:, 0], pset.pos[:, 1]
    k = 2 * np.pi
    vel = np.column_stack([np.sin(k * x) * np.cos(k * y) + 0.3 * y, 0.5 * np.cos(k * x) + x * y])
    rho = 1.0 + 0.01 * np.sin(k * x) * np.cos(0.5 * k * y)
    return Simulation(particles=Particles(pos=pset.pos, vel=vel, rho=rho, volume=pset.vol), box=pset.box,
                      h=pset.h, scheme=scheme, kernel=KERNEL, eos=LinearEOS(c0=10.0, rho0=1.0),
                      viscosity=viscosity, diffusion=diffusion, threads=1, skin=0.0)


def _rhs(sim, vel=None, p=None, rho=None, grad_rho=None):
    """The solver's compiled pair loop on its own state, with some inputs replaced."""
    terms = pair_terms(sim, vel=vel, p=p, rho=rho, grad_rho=grad_rho)
    return terms.acc, terms.dq


def _operators(sim, rho=None):
    """The consistency operators on the same arrays (positions, volumes, masses, density)."""
    pos, vel, rho0, vol, mass, p, _ = sim.pair_inputs(sim.state)
    rho = rho0 if rho is None else rho
    mod = cs.operators_module(KERNEL)
    par = cs.kernel_parameters(KERNEL, sim.h)
    n = sim.n
    nb = (sim.nbr, sim.count)
    rho_sum, i2, b = np.empty(n), np.empty((n, 2)), np.empty((n, 2, 2))
    mod.kernel_moments(pos, vol, mass, sim.nbr, sim.count, sim.lengths, par, n, rho_sum, i2, b)
    scal = cs.scalar_operator_arrays(mod, pos, vol, mass, rho, b, np.column_stack([p, rho]), nb, sim.lengths, par)
    vec = cs.vector_operator_arrays(mod, pos, vol, mass, rho, vel[:, None, :].copy(), nb, sim.lengths, par)
    return scal, vec, mod, par


def _close(a, b):
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= RTOL * scale, np.abs(a - b).max() / scale


SETS = ("box", "slab")
MOMENTUM = {"1": "grad_ham", "2": "grad_ham", "3": "grad_vol", "4": "grad_vol", "4bis": "grad_vol", "5": "grad_sym"}
EVOLUTION = {"2": "drho_mass", "4": "dvol", "4bis": "dvol", "5": "div"}


@pytest.mark.parametrize("set_name", SETS)
@pytest.mark.parametrize("scheme", list(MOMENTUM))
def test_momentum_evolution_and_mg_terms_equal_the_solver(set_name, scheme):
    sim = _simulation(_particle_set(set_name), scheme, viscosity=MonaghanGingoldViscosity(mu=0.7))
    pos, vel, rho, vol, mass, p, _ = sim.pair_inputs(sim.state)
    scal, vec, _, _ = _operators(sim)
    # momentum: velocities zero, so only the pressure pair term acts
    acc, _ = _rhs(sim, vel=np.zeros_like(vel))
    grad = scal[MOMENTUM[scheme]][:, 0]
    rho_scale = rho if MOMENTUM[scheme] != "grad_vol" else mass / vol
    _close(acc, -grad / rho_scale[:, None])
    # continuity / volume evolution and MG viscosity: pressure zero
    acc, dq = _rhs(sim, p=np.zeros_like(p))
    _close(acc, 0.7 * (vol / mass)[:, None] * vec["mg"][:, 0])
    if scheme in EVOLUTION:
        expected = vec[EVOLUTION[scheme]][:, 0]
        _close(dq, -rho * expected if scheme == "5" else expected)


@pytest.mark.parametrize("set_name", SETS)
def test_morris_and_molteni_colagrossi_terms_equal_the_solver(set_name):
    sim = _simulation(_particle_set(set_name), "5", viscosity=MorrisViscosity(mu=0.7),
                      diffusion=MolteniColagrossiDiffusion(delta=0.1))
    pos, vel, rho, vol, mass, p, grad_rho = sim.pair_inputs(sim.state)
    scal, vec, mod, par = _operators(sim)
    acc, _ = _rhs(sim, p=np.zeros_like(p))
    _close(acc, 0.7 * (vol / mass)[:, None] * vec["morris"][:, 0])
    # diffusion alone: no velocity, so the continuity term is zero
    _, dq = _rhs(sim, vel=np.zeros_like(vel))
    mc, an = np.empty(sim.n), np.empty(sim.n)
    mod.density_diffusion(pos, vol, rho, np.zeros((sim.n, 2)), sim.nbr, sim.count, sim.lengths, par, sim.n, mc, an)
    _close(dq, sim.par[P_DIFF_COEF] * mc)
    assert np.abs(dq).max() > 1e-3  # a non-trivial term was compared


@pytest.mark.parametrize("set_name", SETS)
def test_antuono_terms_equal_the_solver(set_name):
    sim = _simulation(_particle_set(set_name), "5", viscosity=MonaghanGingoldViscosity(mu=0.7),
                      diffusion=AntuonoDiffusion(delta=0.1))
    pos, vel, rho, vol, mass, p, grad_rho = sim.pair_inputs(sim.state)
    scal, vec, mod, par = _operators(sim)
    # the solver's renormalised density gradient is the consistency study's grad-renorm
    _close(grad_rho, scal["grad_renorm"][:, 1])
    _, dq = _rhs(sim, vel=np.zeros_like(vel))
    mc, an = np.empty(sim.n), np.empty(sim.n)
    mod.density_diffusion(pos, vol, rho, scal["grad_renorm"][:, 1].copy(), sim.nbr, sim.count, sim.lengths, par,
                          sim.n, mc, an)
    _close(dq, sim.par[P_DIFF_COEF] * an)
    # the correction is not zero here: the test tells the two forms apart
    assert np.abs(an - mc).max() > 1e-2 * np.abs(mc).max()


def test_a_wrong_binding_is_refused_naming_it():
    from solver.specialise import specialise

    with pytest.raises(ValueError, match="kernel_shapee"):
        specialise("solver.operators_template", {"kernel_shapee": KERNEL.shape})
    with pytest.raises(ValueError, match="kernel_shape: expected a function"):
        specialise("solver.operators_template", {"kernel_shape": "wendland"})
