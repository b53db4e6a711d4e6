"""The solver's operators on a particle set (``solver.operators_template``, the right-hand
side's own pair functions), their per-particle errors, region norms and the weak integrals."""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
import numpy as np
from solver import registry
from solver.kernels import Kernel
from solver.neighbours import neighbour_list
from solver.params import pair_parameters
from solver.specialise import specialise

from .sets import DISC_RADIUS, ETA2_FACTOR, NORMS, OPERATOR_NAMES, OPERATORS, ParticleSet, REGIONS, SCALAR_FIELDS, ScalarField, VECTOR_FIELDS, VISCOSITIES, estimated_pairs, make_set


def operators_module(kernel: Kernel):
    """The operator loops specialised for ``kernel`` (one generated module per kernel)."""
    return specialise("solver.operators_template",
                      {"kernel_shape": kernel.shape, "kernel_dshape_over_q": kernel.dshape_over_q})


def viscous_operator_module(kernel: Kernel, viscosity: str):
    """The operator loops specialised for ``kernel`` and the registry viscosity ``viscosity``
    (its ``viscous_pair``; ``viscous_operator`` sums it as the right-hand side does)."""
    return specialise("solver.operators_template",
                      {"kernel_shape": kernel.shape, "kernel_dshape_over_q": kernel.dshape_over_q,
                       "viscous_pair": registry.viscosities[viscosity].slots["viscous_pair"]})


def kernel_parameters(kernel: Kernel, h: float, eta2_factor: float = ETA2_FACTOR) -> np.ndarray:
    """The runtime vector ``par`` of the operator loops (the solver's layout, ``solver.params``)."""
    return pair_parameters(kernel, h, eta2_factor=eta2_factor)


def fields_for(set_name):
    """The scalar and vector fields defined on a particle set (periodic fields in the box)."""
    return ([f for f in SCALAR_FIELDS if set_name in f.sets],
            [f for f in VECTOR_FIELDS if set_name in f.sets])


def evaluate_operators(pset: ParticleSet, kernel: Kernel, scalar_fields=None, vector_fields=None,
                       eta2_factor=ETA2_FACTOR, neighbours=None) -> dict:
    """All operators at every particle of ``pset`` for the given fields (default: those
    defined on the set). Returns per-particle arrays, particle index first, and the
    neighbour rows used (``neighbours``, reusable for a second evaluation of the same set)."""
    if scalar_fields is None or vector_fields is None:
        s_default, v_default = fields_for(pset.name)
        scalar_fields = s_default if scalar_fields is None else scalar_fields
        vector_fields = v_default if vector_fields is None else vector_fields
    mod = operators_module(kernel)
    n = pset.n
    par = kernel_parameters(kernel, pset.h, eta2_factor)
    if neighbours is None:
        # rows sized from the lattice estimate: avoids the search's retry with wider rows
        guess = int(math.pi * (kernel.support * pset.h / pset.dx) ** 2 * 1.2) + 16
        neighbours = neighbour_list(pset.pos, kernel.support * pset.h, pset.box, guess)
    nbr, count = neighbours
    lengths = pset.box.periodic_lengths()
    pos = np.ascontiguousarray(pset.pos)
    vol = pset.vol
    mass = vol * 1.0  # rho0 = 1
    x, y = pos[:, 0], pos[:, 1]
    out = {"nbr_count": count, "neighbours": neighbours}
    rho = np.empty(n)
    i2 = np.empty((n, 2))
    b = np.empty((n, 2, 2))
    mod.kernel_moments(pos, vol, mass, nbr, count, lengths, par, n, rho, i2, b)
    out.update(rho=rho, I2=i2, B=b)
    ns = len(scalar_fields)
    f = np.ascontiguousarray(np.stack([sf.value(x, y) for sf in scalar_fields], 1)) if ns else np.zeros((n, 0))
    arr = scalar_operator_arrays(mod, pos, vol, mass, rho, b, f, neighbours, lengths, par)
    out.update(arr)
    nv = len(vector_fields)
    u = np.ascontiguousarray(np.stack([vf.value(x, y) for vf in vector_fields], 1)) if nv else np.zeros((n, 0, 2))
    out.update(vector_operator_arrays(mod, pos, vol, mass, rho, u, neighbours, lengths, par))
    for visc in VISCOSITIES:  # the viscous terms the fused vector loop does not compute
        if visc not in out:
            out[visc] = viscous_operator_arrays(kernel, visc, pos, vol, mass, u, neighbours, lengths, par)
    out.update(p=f, u=u, scalar_fields=scalar_fields, vector_fields=vector_fields)
    return out


def scalar_operator_arrays(mod, pos, vol, mass, rho, b, f, neighbours, lengths, par) -> dict:
    """``scalar_operators`` of ``mod`` on fields ``f[i, s]``: grad_sym, grad_ham, grad_vol,
    grad_plain, grad_renorm (``(n, s, 2)``) and lap (``(n, s)``)."""
    n, ns = pos.shape[0], f.shape[1]
    nbr, count = neighbours
    arr = {k: np.zeros((n, ns, 2)) for k in ("grad_sym", "grad_ham", "grad_vol", "grad_plain", "grad_renorm")}
    arr["lap"] = np.zeros((n, ns))
    if ns:
        mod.scalar_operators(pos, vol, mass, rho, b, f, nbr, count, lengths, par, n, arr["grad_sym"],
                             arr["grad_ham"], arr["grad_vol"], arr["grad_plain"], arr["grad_renorm"], arr["lap"])
    return arr


def vector_operator_arrays(mod, pos, vol, mass, rho, u, neighbours, lengths, par) -> dict:
    """``vector_operators`` of ``mod`` on fields ``u[i, v, :]``: div, drho_mass, dvol
    (``(n, v)``), mg and morris (``(n, v, 2)``)."""
    n, nv = pos.shape[0], u.shape[1]
    nbr, count = neighbours
    arr = {k: np.zeros((n, nv)) for k in ("div", "drho_mass", "dvol")}
    arr.update(mg=np.zeros((n, nv, 2)), morris=np.zeros((n, nv, 2)))
    if nv:
        mod.vector_operators(pos, vol, mass, rho, u, nbr, count, lengths, par, n, arr["div"], arr["drho_mass"],
                             arr["dvol"], arr["mg"], arr["morris"])
    return arr


def viscous_operator_arrays(kernel, viscosity, pos, vol, mass, u, neighbours, lengths, par) -> np.ndarray:
    """``viscous_operator`` of the registry viscosity ``viscosity`` on fields ``u[i, v, :]``
    (``(n, v, 2)``), with the density ``m / V`` of a run at rest (``rho0`` on the study's sets):
    the viscous acceleration is ``mu V_i / m_i`` times it."""
    n, nv = pos.shape[0], u.shape[1]
    nbr, count = neighbours
    out = np.zeros((n, nv, 2))
    if nv:
        viscous_operator_module(kernel, viscosity).viscous_operator(pos, vol, mass, mass / vol, u, nbr, count,
                                                                   lengths, par, n, out)
    return out


def particle_errors(res: dict, x, y, eta0: dict | None = None) -> dict:
    """Per-particle error magnitudes ``{(operator, field): e_i}`` of an evaluation ``res``
    (``evaluate_operators``) against the exact operators of its fields. ``eta0`` is an
    optional second evaluation with ``eta = 0``, whose viscous/Laplacian errors are added as
    ``<operator>-eta0``."""
    out = {}
    out[("I2", "none")] = np.linalg.norm(res["I2"], axis=1)
    i4 = np.eye(2)[None] - np.transpose(res["B"], (0, 2, 1))
    out[("I4", "none")] = np.linalg.norm(i4, axis=(1, 2))
    for s, sf in enumerate(res["scalar_fields"]):
        g = sf.grad(x, y)
        for op in ("grad-sym", "grad-ham", "grad-plain", "grad-renorm"):
            out[(op, sf.name)] = np.linalg.norm(res[op.replace("-", "_")][:, s] - g, axis=1)
        out[("laplacian", sf.name)] = np.abs(res["lap"][:, s] - sf.lap(x, y))
        if eta0 is not None:
            out[("laplacian-eta0", sf.name)] = np.abs(eta0["lap"][:, s] - sf.lap(x, y))
    for v, vf in enumerate(res["vector_fields"]):
        jac, lap, gdiv = vf.jac(x, y), vf.lap(x, y), vf.grad_div(x, y)
        out[("div", vf.name)] = np.abs(res["div"][:, v] - (jac[:, 0, 0] + jac[:, 1, 1]))
        out[("mg", vf.name)] = np.linalg.norm(res["mg"][:, v] - (lap + 2.0 * gdiv), axis=1)
        out[("mg-vs-lap", vf.name)] = np.linalg.norm(res["mg"][:, v] - lap, axis=1)
        out[("morris", vf.name)] = np.linalg.norm(res["morris"][:, v] - lap, axis=1)
        target = {"lap u": lap, "lap u + 2 grad div u": lap + 2.0 * gdiv}
        for visc in VISCOSITIES:  # the other registry viscosities against their limit
            if (visc, vf.name) not in out:
                out[(visc, vf.name)] = np.linalg.norm(res[visc][:, v] - target[OPERATORS[visc][1]], axis=1)
                if eta0 is not None:
                    out[(f"{visc}-eta0", vf.name)] = np.linalg.norm(eta0[visc][:, v] - target[OPERATORS[visc][1]],
                                                                    axis=1)
        if eta0 is not None:
            out[("mg-eta0", vf.name)] = np.linalg.norm(eta0["mg"][:, v] - (lap + 2.0 * gdiv), axis=1)
            out[("morris-eta0", vf.name)] = np.linalg.norm(eta0["morris"][:, v] - lap, axis=1)
    return out


def region_norms(e, region) -> np.ndarray:
    """``[[l2, linf] for interior, surface]`` of per-particle errors ``e``: RMS and maximum
    over the particles of each region (NaN for an empty region)."""
    out = np.full((len(REGIONS), len(NORMS)), np.nan)
    for r in range(len(REGIONS)):
        sel = e[region == r]
        if sel.size:
            out[r, 0] = math.sqrt(float(np.mean(sel * sel)))
            out[r, 1] = float(np.max(sel))
    return out


def slab_quadrature(depth, nx=256, ny=96):
    """Points and weights on ``[0, 1) x [-D, 0]``: midpoint rule in the periodic x (spectral
    for trigonometric integrands), Gauss-Legendre in y."""
    xg = (np.arange(nx) + 0.5) / nx
    t, w = np.polynomial.legendre.leggauss(ny)
    yg = 0.5 * depth * (t - 1.0)
    X, Y = np.meshgrid(xg, yg, indexing="ij")
    Wt = np.outer(np.full(nx, 1.0 / nx), 0.5 * depth * w)
    return X.ravel(), Y.ravel(), Wt.ravel()


def slab_boundary(depth, nx=512):
    """Points, outward normals and length weights of the slab's two free surfaces."""
    xg = (np.arange(nx) + 0.5) / nx
    x = np.concatenate([xg, xg])
    y = np.concatenate([np.zeros(nx), np.full(nx, -depth)])
    n = np.concatenate([np.tile([0.0, 1.0], (nx, 1)), np.tile([0.0, -1.0], (nx, 1))])
    return x, y, n, np.full(2 * nx, 1.0 / nx)


def disc_quadrature(radius=DISC_RADIUS, nr=96, nt=512):
    """Gauss-Legendre in r (weight r dr) times the periodic midpoint rule in theta."""
    t, w = np.polynomial.legendre.leggauss(nr)
    r = 0.5 * radius * (t + 1.0)
    th = 2.0 * math.pi * (np.arange(nt) + 0.5) / nt
    R, T = np.meshgrid(r, th, indexing="ij")
    Wt = np.outer(0.5 * radius * w * r, np.full(nt, 2.0 * math.pi / nt))
    return (R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), Wt.ravel()


def disc_boundary(radius=DISC_RADIUS, nt=1024):
    th = 2.0 * math.pi * (np.arange(nt) + 0.5) / nt
    n = np.column_stack([np.cos(th), np.sin(th)])
    return radius * n[:, 0], radius * n[:, 1], n, np.full(nt, 2.0 * math.pi * radius / nt)


def exact_integrals(pset: ParticleSet, sf: ScalarField, vfields) -> dict:
    """Cached ``_exact_integrals`` (they depend on the domain and the fields only)."""
    key = (pset.name, pset.depth if pset.name == "slab" else 0.0, sf.name, tuple(v.name for v in vfields))
    if key not in _EXACT_CACHE:
        _EXACT_CACHE[key] = _exact_integrals(pset, sf, vfields)
    return dict(_EXACT_CACHE[key])


_EXACT_CACHE: dict = {}


def _exact_integrals(pset: ParticleSet, sf: ScalarField, vfields) -> dict:
    """Exact integrals over the set's domain (slab: the tiled depth; disc: the unit disc):
    ``int p div u``, ``oint p u.n``, ``int u.grad p`` for (sf, first vector field), and per
    vector field ``int 2 D:D``, ``int |grad u|^2``, ``int (div u)^2``."""
    if pset.name == "slab":
        x, y, w = slab_quadrature(pset.depth)
        bx, by, bn, bw = slab_boundary(pset.depth)
    else:
        x, y, w = disc_quadrature()
        bx, by, bn, bw = disc_boundary()
    out = {}
    vf = vfields[0]
    jac = vf.jac(x, y)
    div = jac[:, 0, 0] + jac[:, 1, 1]
    out["p_div_u"] = float(np.sum(w * sf.value(x, y) * div))
    out["u_grad_p"] = float(np.sum(w * np.einsum("ia,ia->i", vf.value(x, y), sf.grad(x, y))))
    out["boundary"] = float(np.sum(bw * sf.value(bx, by) * np.einsum("ia,ia->i", vf.value(bx, by), bn)))
    for v in vfields:
        jac = v.jac(x, y)
        d = 0.5 * (jac + np.transpose(jac, (0, 2, 1)))
        out[("2DD", v.name)] = float(np.sum(w * 2.0 * np.einsum("iab,iab->i", d, d)))
        out[("grad2", v.name)] = float(np.sum(w * np.einsum("iab,iab->i", jac, jac)))
        out[("div2", v.name)] = float(np.sum(w * (jac[:, 0, 0] + jac[:, 1, 1]) ** 2))
    return out


def integrated_quantities(pset: ParticleSet, res: dict, mu=1.0, rho0=1.0) -> dict:
    """The weak (integrated) checks on a set with a free surface:

    - ``sum_i V_i p_i <div u>_i`` against ``int p div u dV = oint p u.n dS - int u.grad p dV``
      (first scalar and first vector field); the SPH sum equals ``-sum_i V_i u_i . <grad p>_i``
      of the symmetric gradient exactly (pairwise antisymmetry), whose surface singularity
      ``2 p_i I2_i`` is what carries the boundary term;
    - per vector field the viscous power ``P = -sum_i m_i u_i . visc_i`` of each of
      ``VISCOSITIES`` (``visc_i = (mu / rho_i)`` times the sums, ``m_i = rho0 V_i``).
    """
    V = pset.vol
    p = res["p"][:, 0]
    u = res["u"]
    out = {
        "weak_div_sph": float(np.sum(V * p * res["div"][:, 0])),
        "weak_div_by_parts": float(-np.sum(V * np.einsum("ia,ia->i", u[:, 0], res["grad_sym"][:, 0]))),
    }
    exact = exact_integrals(pset, res["scalar_fields"][0], res["vector_fields"])
    out.update(exact)
    m = rho0 * V
    for v, vf in enumerate(res["vector_fields"]):
        for visc in VISCOSITIES:
            acc = (mu / rho0) * res[visc][:, v]
            out[("power", visc, vf.name)] = float(-np.sum(m * np.einsum("ia,ia->i", u[:, v], acc)))
    return out


ETA0_OPERATORS = ("laplacian-eta0",) + tuple(f"{v}-eta0" for v in VISCOSITIES)


ALL_OPERATORS = OPERATOR_NAMES + ETA0_OPERATORS


@dataclass
class Evaluation:
    """Region norms ``errors[(operator, field)] -> (region, norm)`` of one configuration and,
    on a set with a free surface, its integrated quantities."""

    n_particles: int
    errors: dict
    integrated: dict
    seconds: float


SERIAL_PAIRS = 2.0e6  # below this many pairs one thread is faster (parallel start-up cost)


@contextmanager
def _threads_for(pairs):
    """Run small sets on one thread: a Numba parallel region costs ~10-20 ms to start when
    the cores are busy, more than the whole evaluation of a few thousand particles."""
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(1 if pairs < SERIAL_PAIRS else numba.config.NUMBA_NUM_THREADS)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def evaluate_configuration(set_name, layout, resolution, hdx, kernel, perturbation=0.1, seed=0,
                           with_eta0=False, integrate=True) -> Evaluation:
    """Build the set, apply every operator to every field defined on it, reduce the errors per
    region. ``with_eta0`` adds the viscous/Laplacian operators evaluated with ``eta = 0``
    (separates the regularisation's bias from the discretisation error)."""
    t0 = time.perf_counter()
    pset = make_set(set_name, layout, resolution, hdx, kernel, perturbation, seed)
    with _threads_for(estimated_pairs(set_name, resolution, hdx, kernel)):
        res = evaluate_operators(pset, kernel)
        eta0 = None
        if with_eta0:
            eta0 = evaluate_operators(pset, kernel, eta2_factor=0.0, neighbours=res["neighbours"])
    x, y = pset.pos[:, 0], pset.pos[:, 1]
    errors = {key: region_norms(e, pset.region) for key, e in particle_errors(res, x, y, eta0).items()}
    integrated = integrated_quantities(pset, res) if (integrate and set_name != "box") else {}
    return Evaluation(pset.n, errors, integrated, time.perf_counter() - t0)
