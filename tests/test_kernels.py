"""Kernel checks (docs/schemes.md): normalisation, zero first moment, derivative, gradient antisymmetry."""
import itertools

import numpy as np
import pytest

from solver.kernels import KERNELS


def lattice_sum(kernel, h, dx, weight):
    """sum over a lattice (offset so that no node sits on the centre) of weight(r_vec) W dx^d."""
    reach = kernel.support * h
    n = int(np.ceil(reach / dx)) + 1
    g = (np.arange(-n, n) + 0.5) * dx
    grids = np.meshgrid(*([g] * kernel.dim), indexing="ij")
    pts = np.stack([x.ravel() for x in grids], axis=1)
    r = np.linalg.norm(pts, axis=1)
    w = kernel.w(r, h)
    return (weight(pts) * w[:, None] if weight(pts).ndim == 2 else weight(pts) * w).sum(0) * dx**kernel.dim


@pytest.mark.parametrize("name,dim", list(itertools.product(KERNELS, (2, 3))))
def test_kernel_integrates_to_one_with_zero_first_moment(name, dim):
    kernel = KERNELS[name](dim=dim)
    h, dx = 1.0, 1.0 / 25.0  # h/dx = 25: the lattice quadrature error is far below 1e-6
    total = lattice_sum(kernel, h, dx, lambda p: np.ones(len(p)))
    assert abs(total - 1.0) < 1e-6
    first = lattice_sum(kernel, h, dx, lambda p: p)
    assert np.all(np.abs(first) < 1e-12)  # symmetric lattice: odd moments cancel to round-off


@pytest.mark.parametrize("name", list(KERNELS))
def test_dshape_over_q_is_the_derivative(name):
    """f'(q)/q from the closed form matches a central difference of f (error O(eps^2))."""
    kernel = KERNELS[name]()
    q = np.linspace(0.05, kernel.support - 0.05, 97)
    eps = 1e-6
    f = np.vectorize(kernel.shape)
    fd = (f(q + eps) - f(q - eps)) / (2 * eps) / q
    exact = np.vectorize(kernel.dshape_over_q)(q)
    assert np.allclose(exact, fd, rtol=1e-6, atol=1e-7)
    assert kernel.shape(kernel.support) == 0.0 and kernel.dshape_over_q(kernel.support) == 0.0


@pytest.mark.parametrize("name", list(KERNELS))
def test_gradient_is_antisymmetric_in_the_compiled_pair_loop(name):
    """grad_i W_ij = -grad_j W_ij in the code the solver runs: the compiled pair loop on pairs
    that straddle the periodic boundary (minimum image) gives m_i a_i = -m_j a_j to round-off
    for scheme 5's symmetric pair force. The kernel's W' <= 0 (grad_i W_ij points from i to j)."""
    from solver import LinearEOS, Particles, Simulation
    from solver.kernels import kernel_from_name
    from solver.neighbours import Box

    kernel = kernel_from_name(name)
    rng = np.random.default_rng(1)
    h = 0.1
    for _ in range(5):
        xi = rng.uniform(0.0, 0.05, 2)
        xj = np.array([1.0 - rng.uniform(0.0, 0.05), rng.uniform(0.0, 0.05)])  # across x = 0
        pos = np.array([xi, xj])
        rho = np.array([1.0 + rng.uniform(0, 0.01), 1.0 - rng.uniform(0, 0.01)])
        sim = Simulation(particles=Particles(pos=pos, vel=np.zeros((2, 2)), rho=rho, volume=np.array([1e-3, 2e-3])),
                         box=Box((0.0, 0.0), (1.0, 1.0), (True, True)), h=h, scheme="5", kernel=kernel,
                         eos=LinearEOS(c0=10.0, rho0=1.0, background_pressure=1.0), threads=1)
        acc = sim.derivatives(sim.state).acc
        force = sim.mass[:, None] * acc
        assert np.abs(force).max() > 0  # the pair interacts
        np.testing.assert_allclose(force[0], -force[1], rtol=1e-12, atol=1e-15 * np.abs(force).max())
    r = np.linspace(0.01, kernel.support * h, 50)
    assert np.all(kernel.grad_factor(r, h) <= 0)


def test_unguarded_wendland_derivative_equals_the_kernel_inside_the_support():
    """The benchmark's control loop binds ``wendland_c2_dshape_over_q_within_support`` (no
    ``q >= 2`` test): inside the support it is the kernel's ``f'(q)/q`` bit for bit."""
    from solver.kernels import wendland_c2_dshape_over_q, wendland_c2_dshape_over_q_within_support

    q = np.linspace(0.0, 2.0, 401)[:-1]
    a = np.array([wendland_c2_dshape_over_q(x) for x in q])
    b = np.array([wendland_c2_dshape_over_q_within_support(x) for x in q])
    assert np.array_equal(a, b)
