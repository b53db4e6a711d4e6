"""Physics components: schemes, viscous terms, density diffusion, body forces.

Components are small frozen dataclasses, passed to ``solver.Simulation`` by keyword with
``None`` meaning "off". Each one names the ``@njit`` pair functions it contributes; the
right-hand-side builder (``solver.specialise``) binds those into a compiled loop, so a component
that is off contributes no code at all. ``solver.registry`` lists them by name, with their
traits.

A pair function's parameters are its declared signature: the generated loop calls it with the
loop variables of those names (``solver.registry.SLOTS`` lists what each slot offers), e.g. the
momentum coefficients take ``(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from numba import njit

from solver.density import DENSITY_MODELS

# --------------------------------------------------------------------------------------------
# Momentum pair coefficients: du_i/dt += c_ij grad_i W_ij  (docs/schemes.md, "The five schemes")


@njit(cache=True, inline="always")
def hamiltonian_momentum(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Schemes 1, 2: ``du_i/dt = - sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad_i W_ij``."""
    return -m_j * (p_i / (rho_i * rho_i) + p_j / (rho_j * rho_j))


@njit(cache=True, inline="always")
def volume_momentum(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Schemes 3, 4, 4bis: ``m_i du_i/dt = - sum_j (p_i V_i^2 + p_j V_j^2) grad_i W_ij``."""
    return -(p_i * V_i * V_i + p_j * V_j * V_j) / m_i


@njit(cache=True, inline="always")
def symmetric_momentum(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Scheme 5: ``du_i/dt = - (1/rho_i) sum_j (p_i + p_j) grad_i W_ij V_j``."""
    return -(p_i + p_j) * V_j / rho_i


@njit(cache=True, inline="always")
def difference_momentum(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Corrected scheme: ``du_i/dt = - (1/rho_i) sum_j (p_j - p_i) L_i grad_i W_ij V_j``
    (the loop applies ``L_i``); zero for a uniform pressure on any particle set, exact for a
    linear one with ``L_i`` (docs/corrected_scheme.md). Not pairwise antisymmetric."""
    return -(p_j - p_i) * V_j / rho_i


# Evolution pair coefficients: dq_i/dt += c_ij (u_i - u_j) . grad_i W_ij, q = rho or V


@njit(cache=True, inline="always")
def mass_continuity(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Scheme 2: ``drho_i/dt = sum_j m_j u_ij . grad_i W_ij``."""
    return m_j


@njit(cache=True, inline="always")
def volume_continuity(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Scheme 5: ``drho_i/dt = rho_i sum_j u_ij . grad_i W_ij V_j``."""
    return rho_i * V_j


@njit(cache=True, inline="always")
def volume_evolution(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Schemes 4, 4bis: ``dV_i/dt = - V_i^2 sum_j u_ij . grad_i W_ij`` (the exact time
    derivative of ``1 / sum_j W_ij``; the slide's sign is wrong, docs/schemes.md)."""
    return -V_i * V_i


@njit(cache=True, inline="always")
def no_evolution(p_i, p_j, rho_i, rho_j, V_i, V_j, m_i, m_j):
    """Schemes 1, 3: density/volume follow from positions, nothing is time-evolved."""
    return 0.0


@dataclass(frozen=True)
class Scheme:
    """One of the lecture's schemes (docs/schemes.md). ``density_model`` says how rho and V are
    obtained: summed from positions, or time-evolved (``evolved`` names the ODE variable)."""

    name: str
    density_model: str  # summation | continuity | volume-summation | volume-evolved | volume-shepard
    momentum: object
    evolution: object
    description: str
    supports_diffusion: bool = False
    corrected: bool = False  # first-order kernel-gradient correction L_i grad_i W_ij by default

    @property
    def density(self):
        """The density model object (``solver.density``): initial masses, fields of a state."""
        return DENSITY_MODELS[self.density_model]

    @property
    def evolved(self):
        """The time-evolved density-like variable: 'rho', 'volume' or None."""
        return self.density.evolved


SCHEMES: dict[str, Scheme] = {
    s.name: s
    for s in (
        Scheme("1", "summation", hamiltonian_momentum, no_evolution,
               "density summation, Hamiltonian momentum"),
        Scheme("2", "continuity", hamiltonian_momentum, mass_continuity,
               "continuity (m_j), Hamiltonian momentum", supports_diffusion=True),
        Scheme("3", "volume-summation", volume_momentum, no_evolution,
               "volume estimator V = 1/sum W"),
        Scheme("4", "volume-evolved", volume_momentum, volume_evolution,
               "time-evolved volume dV/dt = -V^2 sum u_ij.gradW"),
        Scheme("4bis", "volume-shepard", volume_momentum, volume_evolution,
               "time-evolved volume, Shepard density"),
        Scheme("5", "continuity", symmetric_momentum, volume_continuity,
               "mollified Navier-Stokes: rho div u with V_j, symmetric (p_i + p_j) gradient",
               supports_diffusion=True),
    )
}


# Beside the lecture's schemes, not among them: ``SCHEMES`` is what the lecture's studies
# (stability, work-precision, the conservation tests) iterate over, and the corrected scheme
# is not pairwise antisymmetric (docs/corrected_scheme.md).
CORRECTED_SCHEMES: dict[str, Scheme] = {
    s.name: s
    for s in (
        Scheme("corrected", "continuity", difference_momentum, volume_continuity,
               "first-order consistent: rho L_i-corrected div u, (p_j - p_i) L_i grad W",
               supports_diffusion=True, corrected=True),
    )
}
ALL_SCHEMES: dict[str, Scheme] = {**SCHEMES, **CORRECTED_SCHEMES}


def scheme_from_name(name) -> Scheme:
    try:
        return ALL_SCHEMES[str(name)]
    except KeyError:
        raise ValueError(f"scheme: unknown scheme {name!r}; accepted: {', '.join(ALL_SCHEMES)}") from None


# --------------------------------------------------------------------------------------------
# Viscous terms. Pair function: (u_ij, r_ij, r^2, grad_i W_ij, eta^2) -> vector that is summed
# with weight V_j and finally multiplied by mu / rho_i.


@njit(cache=True, inline="always")
def monaghan_gingold_pair(dux, duy, dx, dy, r2, gx, gy, eta2, dim_factor):
    """MG: ``2 (d+2) [u_ij . r_ij / (r^2 + eta^2)] grad_i W_ij``."""
    s = dim_factor * (dux * dx + duy * dy) / (r2 + eta2)
    return s * gx, s * gy


@njit(cache=True, inline="always")
def morris_pair(dux, duy, dx, dy, r2, gx, gy, eta2, dim_factor):
    """Morris et al. (1997): ``2 [r_ij . grad_i W_ij / (r^2 + eta^2)] u_ij``."""
    s = 2.0 * (dx * gx + dy * gy) / (r2 + eta2)
    return s * dux, s * duy


@njit(cache=True, inline="always")
def espanol_revenga_pair(dux, duy, dx, dy, r2, gx, gy, eta2, rho_i, rho_j, V_i, V_j, rho0):
    """Espanol & Revenga (2003), the viscous term of the transport-velocity scheme (Adami, Hu &
    Adams 2013, eq. 8): ``m_i a_i = sum_j (V_i^2 + V_j^2) eta_ij [r_ij . grad_i W_ij / (r^2 +
    eta^2)] u_ij`` with the inter-particle viscosity ``eta_ij = 2 eta_i eta_j / (eta_i + eta_j)``
    (their eq. 6), ``eta_i = nu rho_i``, ``nu = mu / rho0``. As the loop's pair vector
    (``a_i = (mu V_i / m_i) sum_j v_ij V_j``): ``v_ij = [(V_i^2 + V_j^2) / (V_i V_j)]
    [2 rho_i rho_j / (rho0 (rho_i + rho_j))] [r_ij . grad_i W_ij / (r^2 + eta^2)] u_ij``.
    With equal volumes and densities it is the Morris pair (docs/schemes.md, section 6)."""
    s = (V_i * V_i + V_j * V_j) / (V_i * V_j) * (2.0 * rho_i * rho_j / (rho0 * (rho_i + rho_j))) \
        * (dx * gx + dy * gy) / (r2 + eta2)
    return s * dux, s * duy


@njit(cache=True, inline="always")
def corrected_difference(dux, duy, dx, dy, g00, g01, g10, g11):
    """``u_ij - G_i r_ij`` with ``G_i[a, b] = <d u_a / d x_b>_i`` (corrected): the pair difference
    of the corrected Laplacian, from which the linear part of ``u`` is removed, so that the
    Morris sum of it sees only the curvature (docs/corrected_scheme.md)."""
    return dux - (g00 * dx + g01 * dy), duy - (g10 * dx + g11 * dy)


@njit(cache=True, inline="always")
def laplacian_moment_pair(dx, dy, r2, gx, gy, eta2):
    """``-(r_ij . grad_i W_ij) r^2 / (r^2 + eta^2)``, whose sum with ``V_j`` is ``tr N_i``,
    ``N_i = -sum_j F r^2/(r^2+eta^2) r_ij (x) r_ij V_j``: the Morris sum of a quadratic field
    ``x^T H x / 2`` is ``N_i : H``, so ``2 / tr N_i`` normalises it (exact where ``N_i`` is
    isotropic, e.g. on a square lattice, whatever eta)."""
    return -(dx * gx + dy * gy) * r2 / (r2 + eta2)


@njit(cache=True, inline="always")
def correction_matrix(b00, b01, b10, b11):
    """``L_i = B_i^-1`` (``B_i[a, c] = sum_j (grad_i W_ij)_a (r_j - r_i)_c V_j``); the identity
    where ``B_i`` is singular (an isolated particle), as in ``renormalised_solve``."""
    det = b00 * b11 - b01 * b10
    if abs(det) > 1e-12 * (b00 * b00 + b11 * b11 + 1e-300):
        return b11 / det, -b01 / det, -b10 / det, b00 / det
    return 1.0, 0.0, 0.0, 1.0


@dataclass(frozen=True)
class _ConstantViscosity:
    """What the physical viscous terms with a constant ``mu`` share: the check of ``mu`` and
    the dynamic viscosity the time-step limit reads. Not a component itself (the registry
    holds each viscous term by its own class)."""

    mu: float

    def __post_init__(self):
        if not self.mu >= 0:
            raise ValueError(f"viscosity mu must be >= 0, got {self.mu!r}")

    def dynamic_viscosity(self, h, c0, rho0, dim):
        return self.mu


@dataclass(frozen=True)
class MonaghanGingoldViscosity(_ConstantViscosity):
    """Monaghan & Gingold (1983) viscous term; tends to ``mu lap u + 2 mu grad div u``."""

    name: ClassVar[str] = "mg"
    pair = staticmethod(monaghan_gingold_pair)
    conserves_angular_momentum: ClassVar[bool] = True


@dataclass(frozen=True)
class MorrisViscosity(_ConstantViscosity):
    """Morris, Fox & Zhu (1997) viscous term; tends to ``mu lap u``; not angular-momentum
    conserving."""

    name: ClassVar[str] = "morris"
    pair = staticmethod(morris_pair)
    conserves_angular_momentum: ClassVar[bool] = False


@dataclass(frozen=True)
class EspanolRevengaViscosity(_ConstantViscosity):
    """Espanol & Revenga (2003) viscous term as the transport-velocity scheme writes it (Adami,
    Hu & Adams 2013, eq. 8; ``espanol_revenga_pair``): a Morris-type sum with the volume weight
    ``(V_i^2 + V_j^2)`` and the harmonic mean of ``eta_i = mu rho_i / rho0``; tends to
    ``mu lap u`` (docs/schemes.md, section 6). Pairwise antisymmetric (momentum conserving),
    not angular-momentum conserving."""

    name: ClassVar[str] = "espanol-revenga"
    pair = staticmethod(espanol_revenga_pair)
    conserves_angular_momentum: ClassVar[bool] = False


@dataclass(frozen=True)
class CorrectedLaplacianViscosity:
    """``mu/rho_i <lap u>_i`` with the corrected Laplacian
    ``<lap u>_i = (2 / tr N_i) 2 sum_j [r_ij . grad_i W_ij / (r^2 + eta^2)] (u_ij - G_i r_ij) V_j``
    (Morris pair of ``corrected_difference``; ``G_i`` the corrected velocity gradient): exact for
    linear fields on any particle set and for quadratic ones where ``N_i`` is isotropic, with
    no eta bias (docs/corrected_scheme.md). Neither momentum nor angular momentum conserving.

    ``order = 4`` removes the operator's leading smoothing error: on a set with isotropic
    moments the sum is ``lap u + c h^2 lap^2 u + O(h^4)``, with
    ``c h^2 = (1/16) sum_j w_ij r^4 / sum_j w_ij r^2`` (``w_ij = F r^2/(r^2 + eta^2) V_j``,
    the Morris weights; ``laplacian_deconvolution_factor``), so the viscous term becomes
    ``mu/rho (<lap u> - c h^2 <lap <lap u>>)`` (two more passes of the same operator per
    right-hand side). ``order = 2`` is the plain corrected Laplacian."""

    mu: float
    order: int = 2
    name: ClassVar[str] = "corrected"
    pair = staticmethod(morris_pair)
    conserves_angular_momentum: ClassVar[bool] = False

    def __post_init__(self):
        if not self.mu >= 0:
            raise ValueError(f"viscosity mu must be >= 0, got {self.mu!r}")
        if self.order not in (2, 4):
            raise ValueError(f"viscosity: order of the corrected Laplacian must be 2 or 4, got {self.order!r}")

    def dynamic_viscosity(self, h, c0, rho0, dim):
        return self.mu


@dataclass(frozen=True)
class ArtificialViscosity:
    """Monaghan's artificial viscosity: MG with ``mu = alpha h c0 rho0 / (2 (d+2))``."""

    alpha: float
    name: ClassVar[str] = "artificial"
    pair = staticmethod(monaghan_gingold_pair)
    conserves_angular_momentum: ClassVar[bool] = True

    def __post_init__(self):
        if not self.alpha >= 0:
            raise ValueError(f"artificial viscosity alpha must be >= 0, got {self.alpha!r}")

    def dynamic_viscosity(self, h, c0, rho0, dim):
        return self.alpha * h * c0 * rho0 / (2.0 * (dim + 2))


# --------------------------------------------------------------------------------------------
# Density diffusion (delta-SPH). Only the Molteni-Colagrossi form is a pure pair term; the
# Antuono form adds the renormalised gradients from a pre-pass.


@njit(cache=True, inline="always")
def molteni_colagrossi_pair(rho_i, rho_j, dx, dy, r2, gx, gy, eta2):
    """Molteni & Colagrossi (2009): ``psi_ij . grad_i W_ij`` with
    ``psi_ij = 2 (rho_j - rho_i) (r_j - r_i) / (r^2 + eta^2)``, ``r_j - r_i = -(dx, dy)``."""
    return -2.0 * (rho_j - rho_i) * (dx * gx + dy * gy) / (r2 + eta2)


@njit(cache=True, inline="always")
def antuono_correction_pair(grad_i_x, grad_i_y, grad_j_x, grad_j_y, gx, gy):
    """Antuono et al. (2010): the renormalised-gradient part of ``psi_ij . grad_i W_ij``,
    ``-(<grad rho>^L_i + <grad rho>^L_j) . grad_i W_ij`` (added to the Molteni-Colagrossi pair)."""
    return -((grad_i_x + grad_j_x) * gx + (grad_i_y + grad_j_y) * gy)


@njit(cache=True, inline="always")
def renormalisation_pair(gx, gy, dx, dy, df):
    """One pair's terms of ``B_i = sum_j grad_i W_ij (x) (r_j - r_i) V_j`` (b00, b01, b10, b11)
    and of ``sum_j (f_j - f_i) grad_i W_ij V_j`` (g0, g1), with ``(gx, gy) = grad_i W_ij V_j``,
    ``r_j - r_i = -(dx, dy)`` and ``df = f_j - f_i``: the sums ``renormalised_solve`` takes."""
    return -gx * dx, -gx * dy, -gy * dx, -gy * dy, df * gx, df * gy


@njit(cache=True, inline="always")
def renormalised_solve(b00, b01, b10, b11, g0, g1):
    """``L_i g`` with ``L_i = B_i^-1``, ``B_i[a, c] = sum_j (grad_i W_ij)_a (r_j - r_i)_c V_j``
    (Antuono et al. 2010): exact gradients of linear fields on any particle set. Where ``B_i``
    is singular (an isolated particle) ``g`` is returned unchanged."""
    det = b00 * b11 - b01 * b10
    if abs(det) > 1e-12 * (b00 * b00 + b11 * b11 + 1e-300):
        return (b11 * g0 - b01 * g1) / det, (-b10 * g0 + b00 * g1) / det
    return g0, g1


@dataclass(frozen=True)
class MolteniColagrossiDiffusion:
    """Molteni & Colagrossi (2009): ``D_i = delta h c0 sum_j 2 (rho_j - rho_i)
    (r_j - r_i) . grad_i W_ij / (r^2 + eta^2) V_j``."""

    delta: float = 0.1
    name: ClassVar[str] = "molteni-colagrossi"
    renormalised: ClassVar[bool] = False

    def __post_init__(self):
        if not 0 <= self.delta <= 1:
            raise ValueError(f"delta: density-diffusion coefficient must be in [0, 1], got {self.delta!r}")


@dataclass(frozen=True)
class AntuonoDiffusion:
    """Antuono et al. (2010) full delta-SPH: MC minus the renormalised density gradients
    ``(<grad rho>^L_i + <grad rho>^L_j) . grad_i W_ij``; keeps hydrostatics. The gradients of
    the evaluated state come from a pre-pass over the pairs before the force loop."""

    delta: float = 0.1
    name: ClassVar[str] = "antuono"
    renormalised: ClassVar[bool] = True
    lagged: ClassVar[bool] = False

    def __post_init__(self):
        if not 0 <= self.delta <= 1:
            raise ValueError(f"delta: density-diffusion coefficient must be in [0, 1], got {self.delta!r}")


@dataclass(frozen=True)
class LaggedAntuonoDiffusion(AntuonoDiffusion):
    """Antuono's diffusion with the renormalised density gradients of the *previous*
    evaluation, accumulated inside the force loop (no pre-pass; the first evaluation of a run
    makes one). The pairs' gradients then lag by one evaluation, an O(dt) change of a term
    that is itself O(h^2): docs/performance.md gives the measured cost and accuracy."""

    name: ClassVar[str] = "antuono-lagged"
    lagged: ClassVar[bool] = True


# --------------------------------------------------------------------------------------------
# Body forces


@dataclass(frozen=True)
class Gravity:
    """Constant gravity ``(0, -g)``; potential energy ``m g y``."""

    g: float
    name: ClassVar[str] = "gravity"

    def __post_init__(self):
        if not (self.g >= 0 and math.isfinite(self.g)):
            raise ValueError(f"gravity g must be finite and >= 0, got {self.g!r}")

    def magnitude(self, max_radius):
        return self.g


@dataclass(frozen=True)
class CentralForce:
    """Central force ``-Omega^2 r`` about the origin; potential energy ``m Omega^2 |r|^2 / 2``."""

    omega: float
    name: ClassVar[str] = "central"

    def __post_init__(self):
        if not (self.omega >= 0 and math.isfinite(self.omega)):
            raise ValueError(f"central-force omega must be finite and >= 0, got {self.omega!r}")

    def magnitude(self, max_radius):
        return self.omega**2 * max_radius


# The component names, their classes, pair functions and traits are listed once, in
# ``solver.registry`` (this module only defines the components).


# --------------------------------------------------------------------------------------------
# Particle shifting and free-surface detection


@dataclass(frozen=True)
class DeltaPlusShifting:
    """delta+-SPH particle shifting (Sun, Colagrossi, Marrone & Zhang, CMAME 2017):
    ``dr_i = -C Ma (2h)^2 sum_j [1 + R (W_ij / W(dx))^n] grad_i W_ij V_j`` after every step,
    with ``Ma = max|u| / c0``, ``C`` the CFL number of the step (Sun et al.), ``R = 0.2``,
    ``n = 4``. Near a free surface (``div r < surface_region``) only the component tangent to
    the surface is applied and flagged surface particles (``div r < surface_threshold``,
    Lee et al. 2008) get the tangential part too, so the surface is not smeared out. The shift
    is capped at ``max_fraction * dx`` per step. Shifting moves particles without doing work,
    so the energy budget no longer closes exactly (the residual shows its size)."""

    R: float = 0.2
    n: int = 4
    surface_threshold: float = 1.5
    surface_region: float = 1.8
    max_fraction: float = 0.1
    correct: bool = False  # Taylor correction of u and q after the shift (docs/corrected_scheme.md)
    name: ClassVar[str] = "delta-plus"
    iterations: ClassVar[int] = 1

    def __post_init__(self):
        if not 0 <= self.R <= 1 or self.n < 1:
            raise ValueError(f"shifting: R must be in [0, 1] and n >= 1, got R={self.R}, n={self.n}")
        if not 0 < self.surface_threshold <= self.surface_region <= 2:
            raise ValueError("shifting: need 0 < surface_threshold <= surface_region <= 2")


@dataclass(frozen=True)
class IteratedShifting:
    """Iterated particle shifting (after Huang et al. 2019 and Negi & Ramachandran 2022; see
    docs/corrected_scheme.md): after every step, ``iterations`` times,
    ``dr_i = -coefficient h^2 sum_j [1 + R (W_ij / W(dx))^n] grad_i W_ij V_j`` at the current
    positions (each capped at ``max_fraction dx``), a fixed-point iteration towards a uniform
    distribution whose size does not depend on the speed of sound or the velocity. With
    ``correct`` the velocity and the evolved density are carried to the new positions by a
    first-order Taylor expansion with the corrected gradients at the old ones,
    ``phi_i += <grad phi>^L_i . (r_i^new - r_i^old)``. Free-surface treatment as delta+.

    With ``tolerance > 0`` the iteration stops before an iteration whose largest displacement
    ``max_i |dr_i|`` is below ``tolerance * dx`` (that displacement is not applied; on a set
    already uniform to the tolerance nothing moves and nothing is corrected), so ``iterations``
    is the most per step. ``tolerance = 0`` (the default) is the fixed count. With ``every = k``
    the shift runs after every k-th step only (1, the default: every step). ``taylor_order = 2``
    adds the second-order term of the correction, ``phi_i += (1/2) dr^T H_i dr`` with ``H_i`` the
    corrected gradient of the corrected gradient (symmetrised), at the old positions: without it
    every shift leaves ``-(1/2) dr^T H dr``, on average ``-|dr|^2/4 lap phi``, an anti-diffusion."""

    iterations: int = 3
    coefficient: float = 0.1
    correct: bool = True
    tolerance: float = 0.0
    every: int = 1
    taylor_order: int = 1
    R: float = 0.2
    n: int = 4
    surface_threshold: float = 1.5
    surface_region: float = 1.8
    max_fraction: float = 0.1
    name: ClassVar[str] = "ipst"

    def __post_init__(self):
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 100):
            raise ValueError(f"shifting: iterations must be an integer in [1, 100], got {self.iterations!r}")
        if not 0 < self.coefficient <= 1:
            raise ValueError(f"shifting: coefficient must be in (0, 1], got {self.coefficient!r}")
        if self.taylor_order not in (1, 2):
            raise ValueError(f"shifting: taylor_order must be 1 or 2, got {self.taylor_order!r}")
        if not (isinstance(self.every, int) and 1 <= self.every <= 1000):
            raise ValueError(f"shifting: every must be an integer in [1, 1000] (steps), got {self.every!r}")
        if not (math.isfinite(self.tolerance) and 0 <= self.tolerance <= self.max_fraction):
            raise ValueError(f"shifting: tolerance must be in [0, max_fraction = {self.max_fraction}] (units of dx), "
                             f"got {self.tolerance!r}")
        if not 0 <= self.R <= 1 or self.n < 1:
            raise ValueError(f"shifting: R must be in [0, 1] and n >= 1, got R={self.R}, n={self.n}")
        if not 0 < self.surface_threshold <= self.surface_region <= 2:
            raise ValueError("shifting: need 0 < surface_threshold <= surface_region <= 2")
