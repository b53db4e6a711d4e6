"""Time integrators over the ODE state ``y = (r, u, q, E_v, E_d)``.

``q`` is the time-evolved density-like variable (rho or V, or None for the summation schemes);
``E_v`` and ``E_d`` are the viscous and diffusive energies dissipated so far, integrated with
the same scheme as the particles so that the energy budget closes at the integrator's order.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit


@dataclass
class OdeState:
    pos: np.ndarray
    vel: np.ndarray
    q: np.ndarray | None
    e_visc: float = 0.0
    e_diff: float = 0.0

    def copy(self):
        return OdeState(self.pos.copy(), self.vel.copy(), None if self.q is None else self.q.copy(),
                        self.e_visc, self.e_diff)


@dataclass
class Derivatives:
    acc: np.ndarray
    dq: np.ndarray | None
    visc_power: float
    diff_power: float


# The state updates are serial on purpose: an O(n) pass costs less than 1 % of a right-hand
# side, and every parallel region is a barrier that, on a shared machine, waits for the
# thread that lost its core (nine of them per RK4 step were the larger part of the loss of
# two threads against one under contention).
@njit(cache=True)
def _axpy_flat(x, a, d):
    """``x + a d`` over flat arrays, in one fused pass."""
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = x[i] + a * d[i]
    return out


@njit(cache=True)
def _rk4_flat(x, w, k1, k2, k3, k4):
    """``x + w (k1 + 2 k2 + 2 k3 + k4)`` over flat arrays, one fused pass."""
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = x[i] + w * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return out


def axpy(x, a, d):
    """``x + a d`` for the state's (n, 2) or (n,) arrays (fused: no numpy temporaries)."""
    return _axpy_flat(x.reshape(-1), a, d.reshape(-1)).reshape(x.shape)


def rk4_combine(x, w, k1, k2, k3, k4):
    return _rk4_flat(x.reshape(-1), w, k1.reshape(-1), k2.reshape(-1), k3.reshape(-1),
                     k4.reshape(-1)).reshape(x.shape)


def _axpy(y: OdeState, d_pos, d: Derivatives, a: float) -> OdeState:
    """``y + a * (d_pos, d)`` as a new state."""
    return OdeState(
        axpy(y.pos, a, d_pos),
        axpy(y.vel, a, d.acc),
        None if y.q is None else axpy(y.q, a, d.dq),
        y.e_visc + a * d.visc_power,
        y.e_diff + a * d.diff_power,
    )


@dataclass(frozen=True)
class RungeKutta4:
    """Classical fourth-order Runge-Kutta, four right-hand sides per step.

    ``max_cfl``: the acoustic CFL number (``dt = cfl h / c0``) accepted; 2.0 is below the
    imaginary-axis stability limit 2.83 of RK4 scaled by the largest acoustic eigenvalue of the
    SPH operators (about 1.3 c0 / h for Wendland C2), so bigger values are refused up front.
    """

    name: ClassVar[str] = "rk4"
    order: ClassVar[int] = 4
    rhs_per_step: ClassVar[int] = 4
    default_cfl: ClassVar[float] = 0.5
    max_cfl: ClassVar[float] = 2.0

    def step(self, f, y: OdeState, dt: float, cache=None) -> OdeState:
        k1 = f(y)
        y2 = _axpy(y, y.vel, k1, 0.5 * dt)
        k2 = f(y2)
        y3 = _axpy(y, y2.vel, k2, 0.5 * dt)
        k3 = f(y3)
        y4 = _axpy(y, y3.vel, k3, dt)
        k4 = f(y4)
        w = dt / 6.0
        pos = rk4_combine(y.pos, w, y.vel, y2.vel, y3.vel, y4.vel)
        vel = rk4_combine(y.vel, w, k1.acc, k2.acc, k3.acc, k4.acc)
        q = None if y.q is None else rk4_combine(y.q, w, k1.dq, k2.dq, k3.dq, k4.dq)
        ev = y.e_visc + w * (k1.visc_power + 2 * k2.visc_power + 2 * k3.visc_power + k4.visc_power)
        ed = y.e_diff + w * (k1.diff_power + 2 * k2.diff_power + 2 * k3.diff_power + k4.diff_power)
        return OdeState(pos, vel, q, ev, ed)


@dataclass(frozen=True)
class SymplecticVerlet:
    """Second-order kick-drift-kick velocity Verlet, with the density-like variable ``q``
    treated as a position (advanced with the half-step velocity), i.e. Stoermer-Verlet for the
    partitioned system ``(r, q)`` / ``u``:

    ``u+ = u + dt/2 a(y)``; ``r* = r + dt/2 u+``; ``q' = q + dt dq(r*, u+, q + dt/2 dq(y))``;
    ``r' = r* + dt/2 u+``; ``u' = u+ + dt/2 a(r', q', u+ + dt/2 a(y))``.

    Why this form: the acoustic pair (q from u, u from q) is then leapfrog, stable for
    ``omega dt < 2``. An explicit-midpoint update of q and u (the previous form) has
    ``|R|^2 = 1 + z^4/4`` on the imaginary axis and is weakly unstable at every CFL (measured
    by ``sphverify stability``: limits falling with run length). Angular momentum
    ``sum m r x u`` is conserved to round-off for central forces (each kick uses forces at the
    position it is applied at). Velocity-dependent terms (viscosity) see the predicted
    ``u+ + dt/2 a``, an O(dt^2) estimate of the end-of-step velocity, so the scheme stays
    second order. The end-of-step derivatives are kept in ``cache["d"]`` and reused as the
    next step's first kick (first same as last): 1 right-hand side per step for schemes
    without an evolved density (1, 3), 2 otherwise.
    """

    name: ClassVar[str] = "symplectic"
    order: ClassVar[int] = 2
    rhs_per_step: ClassVar[int] = 2
    default_cfl: ClassVar[float] = 0.25
    max_cfl: ClassVar[float] = 1.0

    def step(self, f, y: OdeState, dt: float, cache=None, adjust=None) -> OdeState:
        """One step; ``adjust(state) -> state`` (particle shifting) acts on the drifted
        positions, the half-step velocity and ``q`` before the last evaluation, which is thus
        at the step's final positions (and stays valid as the next first kick)."""
        cache = {} if cache is None else cache
        d0 = cache.get("d")
        if d0 is None:
            d0 = f(y)
        u_half = axpy(y.vel, 0.5 * dt, d0.acc)
        r_mid = axpy(y.pos, 0.5 * dt, u_half)
        e_diff = y.e_diff
        q = None
        if y.q is not None:
            dm = f(OdeState(r_mid, u_half, axpy(y.q, 0.5 * dt, d0.dq), y.e_visc, y.e_diff))
            q = axpy(y.q, dt, dm.dq)
            e_diff = y.e_diff + dt * dm.diff_power
        pos = axpy(r_mid, 0.5 * dt, u_half)
        if adjust is not None:
            moved = adjust(OdeState(pos, u_half, q, y.e_visc, e_diff))
            pos, u_half, q = moved.pos, moved.vel, moved.q
        u_pred = axpy(u_half, 0.5 * dt, d0.acc)
        d1 = f(OdeState(pos, u_pred, q, y.e_visc, e_diff))
        vel = axpy(u_half, 0.5 * dt, d1.acc)
        cache["d"] = d1
        return OdeState(pos, vel, q, y.e_visc + 0.5 * dt * (d0.visc_power + d1.visc_power), e_diff)


INTEGRATORS = {c.name: c for c in (RungeKutta4, SymplecticVerlet)}  # by name (solver.registry lists them)


def integrator_from_name(name: str):
    try:
        return INTEGRATORS[name]()
    except KeyError:
        raise ValueError(f"integrator: unknown integrator {name!r}; accepted: {', '.join(INTEGRATORS)}") from None
