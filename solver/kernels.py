"""Smoothing kernels.

Each kernel is written as a dimensionless shape ``f(q)``, ``q = r / h``, with
``W(r, h) = sigma_d / h^d * f(q)``. The pair loops need the gradient
``grad_i W_ij = W'(r) r_ij / r``, so every kernel also provides ``f'(q) / q``, which is finite
at ``q = 0`` for all kernels here, and then ``grad_i W_ij = sigma_d / h^(d+2) * (f'(q)/q) r_ij``.

The shape functions are plain ``@njit`` functions; the kernel dataclasses pick them in Python
and the right-hand-side builder (``solver.specialise``) binds them into the compiled loop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar

from numba import njit

# --------------------------------------------------------------------------------------------
# Shape functions f(q) and f'(q)/q


@njit(cache=True, inline="always")
def wendland_c2_shape(q):
    """Wendland C2: ``f = (1 - q/2)^4 (2q + 1)`` on ``0 <= q < 2`` (Wendland 1995)."""
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    t2 = t * t
    return t2 * t2 * (2.0 * q + 1.0)


@njit(cache=True, inline="always")
def wendland_c2_dshape_over_q(q):
    """Wendland C2: ``f'(q)/q = -5 (1 - q/2)^3``."""
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return -5.0 * t * t * t


@njit(cache=True, inline="always")
def wendland_c2_dshape_over_q_within_support(q):
    """``wendland_c2_dshape_over_q`` without its ``q >= 2`` test, for loops that only pass
    ``q < 2`` (the benchmark's minimal loop: separates the kernel's own guard from the cost of
    compiled-out physics)."""
    t = 1.0 - 0.5 * q
    return -5.0 * t * t * t


@njit(cache=True, inline="always")
def wendland_c4_shape(q):
    """Wendland C4: ``f = (1 - q/2)^6 (35/12 q^2 + 3q + 1)`` on ``0 <= q < 2``."""
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    t3 = t * t * t
    return t3 * t3 * ((35.0 / 12.0) * q * q + 3.0 * q + 1.0)


@njit(cache=True, inline="always")
def wendland_c4_dshape_over_q(q):
    """Wendland C4: ``f'(q)/q = -(14/3) (1 - q/2)^5 (1 + 5q/2)``."""
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    t2 = t * t
    return -(14.0 / 3.0) * t2 * t2 * t * (1.0 + 2.5 * q)


@njit(cache=True, inline="always")
def cubic_spline_shape(q):
    """Cubic B-spline (Monaghan & Lattanzio 1985): ``1 - 3/2 q^2 + 3/4 q^3`` (q < 1),
    ``(2 - q)^3 / 4`` (1 <= q < 2)."""
    if q < 1.0:
        return 1.0 - 1.5 * q * q + 0.75 * q * q * q
    if q < 2.0:
        t = 2.0 - q
        return 0.25 * t * t * t
    return 0.0


@njit(cache=True, inline="always")
def cubic_spline_dshape_over_q(q):
    """Cubic B-spline: ``f'(q)/q = -3 + 9/4 q`` (q < 1), ``-3/4 (2 - q)^2 / q`` (1 <= q < 2)."""
    if q < 1.0:
        return -3.0 + 2.25 * q
    if q < 2.0:
        t = 2.0 - q
        return -0.75 * t * t / q
    return 0.0


@njit(cache=True, inline="always")
def quintic_spline_shape(q):
    """Quintic spline (Morris et al. 1997): ``(3-q)^5 - 6(2-q)^5 + 15(1-q)^5`` with the terms
    switched off beyond q = 1, 2, 3."""
    if q >= 3.0:
        return 0.0
    t3 = 3.0 - q
    s = t3 * t3 * t3 * t3 * t3
    if q < 2.0:
        t2 = 2.0 - q
        s -= 6.0 * t2 * t2 * t2 * t2 * t2
    if q < 1.0:
        t1 = 1.0 - q
        s += 15.0 * t1 * t1 * t1 * t1 * t1
    return s


@njit(cache=True, inline="always")
def quintic_spline_dshape_over_q(q):
    """Quintic spline: ``f'(q)/q``; on q < 1 the exact polynomial ``-10 (5q^3 - 12q^2 + 12)``
    avoids the 0/0 at the origin."""
    if q < 1.0:
        return -10.0 * (5.0 * q * q * q - 12.0 * q * q + 12.0)
    if q >= 3.0:
        return 0.0
    t3 = 3.0 - q
    d = -5.0 * t3 * t3 * t3 * t3
    if q < 2.0:
        t2 = 2.0 - q
        d += 30.0 * t2 * t2 * t2 * t2
    return d / q


# --------------------------------------------------------------------------------------------
# Kernel components


@dataclass(frozen=True)
class Kernel:
    """Base of the kernel components. ``dim`` is 2 or 3."""

    dim: int = 2
    name: ClassVar[str] = ""
    support: ClassVar[float] = 2.0  # support radius in units of h
    min_hdx: ClassVar[float] = 1.0  # smallest h/dx accepted: below it the support holds too few neighbours
    sigma: ClassVar[dict] = {}
    shape: ClassVar[Callable]
    dshape_over_q: ClassVar[Callable]

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"kernel dim must be 2 or 3, got {self.dim!r}")

    @property
    def normalisation(self) -> float:
        """``sigma_d`` so that ``W = sigma_d / h^d f(r/h)`` integrates to one."""
        return self.sigma[self.dim]

    def radius(self, h: float) -> float:
        return self.support * h

    def w(self, r, h):
        """Vectorised kernel value (Python side, for tests and diagnostics)."""
        import numpy as np

        q = np.asarray(r, dtype=float) / h
        return self.normalisation / h**self.dim * np.vectorize(self.shape)(q)

    def grad_factor(self, r, h):
        """``W'(r)/r`` so that ``grad_i W_ij = grad_factor * r_ij``."""
        import numpy as np

        q = np.asarray(r, dtype=float) / h
        return self.normalisation / h ** (self.dim + 2) * np.vectorize(self.dshape_over_q)(q)


@dataclass(frozen=True)
class WendlandC2(Kernel):
    """Wendland (1995) C2 kernel, support 2h; the default (no pairing instability)."""

    name: ClassVar[str] = "wendland-c2"
    sigma: ClassVar[dict] = {2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)}
    shape: ClassVar[Callable] = staticmethod(wendland_c2_shape)
    dshape_over_q: ClassVar[Callable] = staticmethod(wendland_c2_dshape_over_q)


@dataclass(frozen=True)
class WendlandC4(Kernel):
    """Wendland (1995) C4 kernel, support 2h."""

    name: ClassVar[str] = "wendland-c4"
    sigma: ClassVar[dict] = {2: 9.0 / (4.0 * math.pi), 3: 495.0 / (256.0 * math.pi)}
    shape: ClassVar[Callable] = staticmethod(wendland_c4_shape)
    dshape_over_q: ClassVar[Callable] = staticmethod(wendland_c4_dshape_over_q)


@dataclass(frozen=True)
class CubicSpline(Kernel):
    """Cubic B-spline (Monaghan & Lattanzio 1985), support 2h."""

    name: ClassVar[str] = "cubic-spline"
    sigma: ClassVar[dict] = {2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}
    shape: ClassVar[Callable] = staticmethod(cubic_spline_shape)
    dshape_over_q: ClassVar[Callable] = staticmethod(cubic_spline_dshape_over_q)


@dataclass(frozen=True)
class QuinticSpline(Kernel):
    """Quintic spline (Morris, Fox & Zhu 1997), support 3h."""

    name: ClassVar[str] = "quintic-spline"
    support: ClassVar[float] = 3.0
    min_hdx: ClassVar[float] = 0.8
    sigma: ClassVar[dict] = {2: 7.0 / (478.0 * math.pi), 3: 1.0 / (120.0 * math.pi)}
    shape: ClassVar[Callable] = staticmethod(quintic_spline_shape)
    dshape_over_q: ClassVar[Callable] = staticmethod(quintic_spline_dshape_over_q)


KERNELS: dict[str, type[Kernel]] = {
    k.name: k for k in (WendlandC2, WendlandC4, CubicSpline, QuinticSpline)
}


def kernel_from_name(name: str, dim: int = 2) -> Kernel:
    try:
        return KERNELS[name](dim=dim)
    except KeyError:
        raise ValueError(
            f"kernel: unknown kernel {name!r}; accepted: {', '.join(KERNELS)}"
        ) from None
