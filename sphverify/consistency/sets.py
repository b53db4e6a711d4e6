"""Particle sets (periodic box, free-surface slab, disc; lattice or perturbed) and the analytic
fields with their exact derivatives."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable
import numpy as np
from solver import registry
from solver.neighbours import Box



K_WAVE = 2.0 * math.pi  # wavenumber of the trigonometric fields (one period per unit length)


ETA2_FACTOR = 0.01  # eta^2 = 0.01 h^2 (docs/schemes.md, viscous terms)


# three quarters of a wavelength: at y = -D, cos(ky) = 0, so p-even and u-even vanish there and
# the boundary term oint p u.n of the weak-divergence check (1/2) comes from the top alone
SLAB_DEPTH = 0.75


DISC_RADIUS = 1.0


DIM = 2


REGIONS = ("interior", "surface")


NORMS = ("l2", "linf")


# the viscous terms of the study (solver.registry names); beyond MG and Morris (one fused loop)
# each is evaluated by its own registry pair function (operators.viscous_operator_arrays)
# (every material viscosity without a pre-pass: the corrected Laplacian has its own study)
VISCOSITIES = tuple(n for n, e in registry.viscosities.items() if e.is_physical_viscosity and not e.prepasses)


@dataclass
class ParticleSet:
    """A static particle set. ``region`` is 0 (interior), 1 (surface layer) or -1 (excluded:
    the slab's bottom layer). ``depth`` is the slab's tiled depth (NaN otherwise)."""

    name: str
    layout: str
    pos: np.ndarray
    vol: np.ndarray
    box: Box
    dx: float
    h: float
    region: np.ndarray
    depth: float = math.nan

    @property
    def n(self) -> int:
        return self.pos.shape[0]


def _perturb(pos, dx, fraction, seed):
    """Uniform displacement of each coordinate in ``[-fraction dx, fraction dx]`` (seeded)."""
    if fraction <= 0.0:
        return pos
    rng = np.random.default_rng(seed)
    return pos + rng.uniform(-fraction * dx, fraction * dx, size=pos.shape)


def _cell_centres(n, dx, start):
    return start + (np.arange(n) + 0.5) * dx


def box_set(resolution, hdx, kernel, perturbation=0.0, seed=0) -> ParticleSet:
    """Periodic unit square, ``resolution`` particles per side; every particle is interior."""
    dx = 1.0 / resolution
    g = _cell_centres(resolution, dx, 0.0)
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = _perturb(np.column_stack([X.ravel(), Y.ravel()]), dx, perturbation, seed) % 1.0
    box = Box((0.0, 0.0), (1.0, 1.0), (True, True))
    box.check_radius(kernel.support * hdx * dx)
    return ParticleSet("box", _layout(perturbation), pos, np.full(len(pos), dx * dx), box, dx,
                       hdx * dx, np.zeros(len(pos), np.int8))


def slab_set(resolution, hdx, kernel, perturbation=0.0, seed=0, depth=SLAB_DEPTH) -> ParticleSet:
    """Layer ``0 <= x < 1`` (periodic) by ``-D <= y <= 0``, ``D = round(depth/dx) dx``, with
    nothing above ``y = 0`` nor below ``y = -D``. Surface layer: ``y > -support``; the bottom
    layer ``y < -D + support`` is excluded from the pointwise statistics (it is a second free
    surface with other field parities)."""
    dx = 1.0 / resolution
    ny = int(round(depth / dx))
    D = ny * dx
    support = kernel.support * hdx * dx
    if D <= 2.0 * support + dx:
        raise ValueError(f"slab: depth {D:g} holds no interior for support {support:g}")
    gx = _cell_centres(resolution, dx, 0.0)
    gy = _cell_centres(ny, dx, -D)
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    pos = _perturb(np.column_stack([X.ravel(), Y.ravel()]), dx, perturbation, seed + 1)
    pos[:, 0] %= 1.0
    box = Box((0.0, -D - support), (1.0, support), (True, False))
    box.check_radius(support)
    region = np.where(pos[:, 1] > -support, 1, np.where(pos[:, 1] < -D + support, -1, 0))
    return ParticleSet("slab", _layout(perturbation), pos, np.full(len(pos), dx * dx), box, dx,
                       hdx * dx, region.astype(np.int8), depth=D)


def disc_set(resolution, hdx, kernel, perturbation=0.0, seed=0, radius=DISC_RADIUS) -> ParticleSet:
    """Cell-centred lattice clipped to ``r < R`` (after the perturbation). Surface layer:
    ``r > R - support``."""
    dx = 1.0 / resolution
    m = int(math.ceil(radius / dx)) + 1
    g = _cell_centres(2 * m, dx, -m * dx)
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = _perturb(np.column_stack([X.ravel(), Y.ravel()]), dx, perturbation, seed + 2)
    pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < radius]
    support = kernel.support * hdx * dx
    box = Box((-radius - support, -radius - support), (radius + support, radius + support))
    region = np.where(np.hypot(pos[:, 0], pos[:, 1]) > radius - support, 1, 0).astype(np.int8)
    return ParticleSet("disc", _layout(perturbation), pos, np.full(len(pos), dx * dx), box, dx,
                       hdx * dx, region)


def _layout(perturbation):
    return "perturbed" if perturbation > 0 else "lattice"


SET_BUILDERS = {"box": box_set, "slab": slab_set, "disc": disc_set}


def make_set(name, layout, resolution, hdx, kernel, perturbation, seed=0) -> ParticleSet:
    frac = perturbation if layout == "perturbed" else 0.0
    return SET_BUILDERS[name](resolution, hdx, kernel, frac, seed)


def estimated_pairs(name, resolution, hdx, kernel) -> float:
    """Neighbour pairs of a set, ``n pi (support h/dx)^2``: the cost (and the memory of the
    fixed-width neighbour rows), used to skip configurations beyond the study's budget."""
    area = {"box": 1.0, "slab": SLAB_DEPTH, "disc": math.pi * DISC_RADIUS**2}[name]
    return area * resolution**2 * math.pi * (kernel.support * hdx) ** 2


@dataclass(frozen=True)
class ScalarField:
    """Scalar field with its exact gradient and Laplacian."""

    name: str
    description: str
    value: Callable
    grad: Callable
    lap: Callable
    sets: tuple = ("box", "slab", "disc")


@dataclass(frozen=True)
class VectorField:
    """Vector field with its exact Jacobian, Laplacian and gradient of divergence."""

    name: str
    description: str
    value: Callable
    jac: Callable
    lap: Callable
    grad_div: Callable
    sets: tuple = ("box", "slab", "disc")


def _trig(x, y):
    k = K_WAVE
    return k, np.cos(k * x), np.sin(k * x), np.cos(k * y), np.sin(k * y)


def _p_even(x, y):
    k, cx, sx, cy, sy = _trig(x, y)
    return cx * cy, np.stack([-k * sx * cy, -k * cx * sy], -1), -2 * k * k * cx * cy


def _p_odd(x, y):
    k, cx, sx, cy, sy = _trig(x, y)
    return cx * sy, np.stack([-k * sx * sy, k * cx * cy], -1), -2 * k * k * cx * sy


def _jac(a00, a01, a10, a11):
    return np.stack([np.stack([a00, a01], -1), np.stack([a10, a11], -1)], -2)


def _u_even(x, y):
    """``u = (sin kx cos ky, cos kx cos ky)``: ``du/dy = 0`` on ``y = 0``, div u != 0."""
    k, cx, sx, cy, sy = _trig(x, y)
    u = np.stack([sx * cy, cx * cy], -1)
    jac = _jac(k * cx * cy, -k * sx * sy, -k * sx * cy, -k * cx * sy)
    grad_div = np.stack([-k * k * sx * (cy - sy), -k * k * cx * (sy + cy)], -1)
    return u, jac, -2 * k * k * u, grad_div


def _u_odd(x, y):
    """``u = (cos kx sin ky, sin kx sin ky)``: ``u = 0``, ``du/dy != 0`` on ``y = 0``."""
    k, cx, sx, cy, sy = _trig(x, y)
    u = np.stack([cx * sy, sx * sy], -1)
    jac = _jac(-k * sx * sy, k * cx * cy, k * cx * sy, k * sx * cy)
    grad_div = np.stack([k * k * cx * (cy - sy), -k * k * sx * (sy + cy)], -1)
    return u, jac, -2 * k * k * u, grad_div


def _u_shear(x, y):
    """``u = (cos ky, 0)``: the whole gradient vanishes on ``y = 0`` (a stress-free shear)."""
    k, cx, sx, cy, sy = _trig(x, y)
    z = np.zeros_like(x)
    u = np.stack([cy, z], -1)
    return u, _jac(z, -k * sy, z, z), np.stack([-k * k * cy, z], -1), np.stack([z, z], -1)


def _u_potential(x, y):
    """``u = grad(cos kx e^{ky}) / k = (-sin kx, cos kx) e^{ky}``: a deep-water wave mode,
    irrotational and divergence-free (``lap u = 0``), ``du/dy = k u != 0`` at ``y = 0``."""
    k, cx, sx, cy, sy = _trig(x, y)
    e = np.exp(k * y)
    u = np.stack([-sx * e, cx * e], -1)
    jac = _jac(-k * cx * e, -k * sx * e, -k * sx * e, k * cx * e)
    z = np.zeros_like(u)
    return u, jac, z, z


def _u_strain(x, y):
    """``u = A (x, -y)``, A = 1: the oscillating drop's velocity (docs/cases.md)."""
    z = np.zeros_like(x)
    o = np.ones_like(x)
    u = np.stack([x, -y], -1)
    zz = np.zeros_like(u)
    return u, _jac(o, z, z, -o), zz, zz


def _u_rotation(x, y):
    """``u = (-y, x)``: rigid rotation, D = 0; a viscous term must give zero."""
    z = np.zeros_like(x)
    o = np.ones_like(x)
    u = np.stack([-y, x], -1)
    zz = np.zeros_like(u)
    return u, _jac(z, -o, o, z), zz, zz


def _scalar(name, desc, fn, sets=("box", "slab", "disc")):
    return ScalarField(name, desc, lambda x, y: fn(x, y)[0], lambda x, y: fn(x, y)[1],
                       lambda x, y: fn(x, y)[2], sets)


def _vector(name, desc, fn, sets=("box", "slab", "disc")):
    return VectorField(name, desc, lambda x, y: fn(x, y)[0], lambda x, y: fn(x, y)[1],
                       lambda x, y: fn(x, y)[2], lambda x, y: fn(x, y)[3], sets)


SCALAR_FIELDS = (
    _scalar("p-even", "cos kx cos ky: dp/dn = 0, p != 0 at y = 0", _p_even),
    _scalar("p-odd", "cos kx sin ky: p = 0, dp/dn != 0 at y = 0", _p_odd),
)


VECTOR_FIELDS = (
    _vector("u-even", "(sin kx cos ky, cos kx cos ky): du/dn = 0 at y = 0", _u_even),
    _vector("u-odd", "(cos kx sin ky, sin kx sin ky): u = 0, du/dn != 0 at y = 0", _u_odd),
    _vector("u-shear", "(cos ky, 0): grad u = 0 at y = 0", _u_shear),
    _vector("u-potential", "(-sin kx, cos kx) e^{ky}: potential wave, du/dn != 0", _u_potential,
            ("slab", "disc")),
    _vector("u-strain", "(x, -y): the drop's linear strain", _u_strain, ("disc",)),
    _vector("u-rotation", "(-y, x): rigid rotation", _u_rotation, ("disc",)),
)


FIELD_NAMES = tuple(f.name for f in SCALAR_FIELDS + VECTOR_FIELDS) + ("none",)


# operator -> kind of field it acts on; "target" says what it is compared with
OPERATORS = {
    "grad-sym": ("scalar", "grad p"),
    "grad-ham": ("scalar", "grad p"),
    "grad-plain": ("scalar", "grad p"),
    "grad-renorm": ("scalar", "grad p"),
    "laplacian": ("scalar", "lap p"),
    "div": ("vector", "div u"),
    "mg": ("vector", "lap u + 2 grad div u"),
    "mg-vs-lap": ("vector", "lap u (MG against the wrong limit)"),
    "morris": ("vector", "lap u"),
    "espanol-revenga": ("vector", "lap u"),
    "I2": ("none", "0"),
    "I4": ("none", "0"),
}


OPERATOR_NAMES = tuple(OPERATORS)
