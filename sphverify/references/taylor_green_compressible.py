"""Weakly-compressible Taylor-Green: the flow a weakly-compressible solver actually approximates.

The solver discretises, in Lagrangian form,

    d rho / dt = -rho div u,    du/dt = -grad p / rho + (mu / rho) lap u,    p = p(rho) (the EOS),

started from the incompressible Taylor-Green fields with ``rho`` from the inverse EOS of the
exact pressure (``TaylorGreen.setup``). At a finite Mach number this flow is not the
incompressible vortex: the initial ``div u = 0`` is not that of the slow compressible flow
(``div u = -(1 / rho c^2) Dp/Dt`` there, and ``u . grad p`` of the vortex is not zero), so
acoustic waves of velocity amplitude ``O(Ma^2 U)`` are excited, and the vortical mode itself is
changed at ``O(Ma^2)``. No resolution removes that part. The velocity error of a run therefore
splits exactly as

    u_sph - u_exact = (u_sph - u_wc) + (u_wc - u_exact)
                      discretisation   compressibility (the model's own error)

where ``u_wc`` is the solution of the equations above. This module computes ``u_wc`` in the
Eulerian form

    d rho / dt = -div(rho u),   du/dt = -(u . grad) u - p'(rho) grad rho / rho + (mu / rho) lap u

on the periodic unit square by Fourier collocation (N x N points, the 2/3 rule on the
products' inputs) and the classical RK4 at an acoustic CFL of 0.5. The solution is smooth
(its spectrum falls geometrically), so a modest N is exact to round-off; ``Solution`` checks
that its highest retained modes are below ``TAIL_TOLERANCE`` of the largest and raises
otherwise. At Ma 0.1, Re 100, t = 1 the compressibility part is an L1 error of 1.0e-3
(2.5e-4 at Ma 0.05, 6.2e-5 at Ma 0.025: Ma^2 to 1 %), tested in tests/test_compressible_reference.py.

Viscous form: ``mu lap u / rho`` (the corrected Laplacian and Morris' operator); the
Monaghan-Gingold term approximates ``(mu / rho)(lap u + 2 grad div u)`` in 2-D, which differs
only where ``div u = O(Ma^2)`` is not zero (a correction of order ``Ma^2 / Re`` that this
reference does not model).
"""
from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

#: Largest |coefficient| of the outermost retained shell (max(|i|, |j|) = the last wavenumber
#: index below the 2/3 cut), relative to the largest, at which the reference counts as
#: resolved. The spectrum falls geometrically, about 4.5x per shell at Ma 0.1, Re 100, t = 1
#: (shell 10: 4.6e-9, shell 15: 1.1e-12, measured with 48 modes), so the truncation error of
#: the velocity is of this order relative to U, far below any error a particle run reaches.
TAIL_TOLERANCE = 1e-8
#: Collocation points per direction tried first, and the most ``reference_velocity`` escalates to.
MODES = 48
MAX_MODES = 192
#: Acoustic CFL of the reference's RK4, dt = CFL dx / (c0 + 1.5 U). Its time error dominates
#: the reference's: at Ma 0.1, Re 100, t = 1, 48 modes, CFL 0.5 is 2.0e-7 of U off the
#: 96-mode, CFL 0.25 solution (the same 2.0e-7 as the dt/2 difference at 48 modes: the modes
#: are not the limit); 0.25 brings it to about 1e-8 (RK4: 16x per halving).
CFL = 0.25
#: Snapshots kept for requests earlier than the latest one (every this many steps).
SNAPSHOT_EVERY = 32
#: Snapshots also written to the disk cache (every this many steps: a multiple of the above), so
#: that other processes (a sweep's workers, the command line, the test suite) resume from them
#: instead of marching from t = 0 again; results are bitwise the same (tested).
DISK_EVERY = 128


@dataclass(frozen=True)
class WeaklyCompressibleTaylorGreen:
    """The weakly-compressible Taylor-Green flow at ``re``, ``mach`` and ``eos`` ("linear" or
    "tait"), unit square, ``U = rho0 = L = 1``; ``modes`` collocation points per direction."""

    re: float
    mach: float
    eos: str = "linear"
    modes: int = MODES

    def __post_init__(self):
        if not (math.isfinite(self.re) and self.re > 0):
            raise ValueError(f"re: must be > 0 and finite, got {self.re!r}")
        if not (math.isfinite(self.mach) and 0 < self.mach <= 0.3):
            raise ValueError(f"mach: must be in (0, 0.3], got {self.mach!r}")
        if self.eos not in ("linear", "tait"):
            raise ValueError(f"eos: must be 'linear' or 'tait', got {self.eos!r}")
        if not (isinstance(self.modes, int) and 8 <= self.modes <= 512 and self.modes % 2 == 0):
            raise ValueError(f"modes: must be an even integer in [8, 512], got {self.modes!r}")


def base_step(re: float, mach: float, modes: int = MODES) -> float:
    """The reference's RK4 step: the acoustic limit ``CFL dx / (c0 + 1.5 U)`` or the viscous
    one ``1 / (nu k_max^2)`` at the 2/3 cut, whichever is smaller."""
    kmax = 2.0 * np.pi * math.sqrt(2.0) * (math.ceil(modes / 3.0) - 1)
    return min(CFL * (1.0 / modes) / (1.0 / mach + 1.5), re / (kmax * kmax))


class Unresolved(ValueError):
    """The reference's outermost retained modes are above ``TAIL_TOLERANCE``."""


def _cache_file(flow: WeaklyCompressibleTaylorGreen) -> Path | None:
    """The disk-cache file of ``flow``'s snapshots, named by a hash of the flow, the marching
    constants and this module's source (None when no cache folder can be made)."""
    try:
        from solver.specialise import cache_dir

        folder = cache_dir() / "references"
        folder.mkdir(parents=True, exist_ok=True)
        source = Path(__file__).read_bytes()
    except OSError:
        return None
    key = hashlib.sha1(repr((flow, CFL, SNAPSHOT_EVERY, DISK_EVERY)).encode() + source).hexdigest()[:16]
    return folder / f"taylor_green_wc_{key}.npz"


def _sound_speed_squared(rho, c0, eos):
    """``p'(rho)``: ``c0^2`` (linear) or ``c0^2 (rho / rho0)^6`` (Tait, gamma 7, rho0 = 1)."""
    return c0 * c0 if eos == "linear" else c0 * c0 * rho**6


def _initial_density(p, c0, eos):
    """Inverse of the EOS for the pressure ``p`` (rho0 = 1, no background pressure)."""
    if eos == "linear":
        return 1.0 + p / (c0 * c0)
    return (1.0 + 7.0 * p / (c0 * c0)) ** (1.0 / 7.0)


class Solution:
    """Time marching of one ``WeaklyCompressibleTaylorGreen`` flow, evaluated on demand:
    ``velocity(pos, t)`` at any points and time. Deterministic: the state at ``t`` is the one
    reached by whole base steps from t = 0 and one final partial step, whatever was asked before."""

    def __init__(self, flow: WeaklyCompressibleTaylorGreen):
        self.flow = flow
        n = flow.modes
        self.n = n
        self.c0 = 1.0 / flow.mach
        self.nu = 1.0 / flow.re  # mu / rho0 with U = L = rho0 = 1
        x = np.arange(n) / n
        X, Y = np.meshgrid(x, x, indexing="ij")
        kx = 2.0 * np.pi * np.fft.fftfreq(n, 1.0 / n)
        ky = 2.0 * np.pi * np.fft.rfftfreq(n, 1.0 / n)
        self.KX, self.KY = np.meshgrid(kx, ky, indexing="ij")
        self.K2 = self.KX**2 + self.KY**2
        kcut = (2.0 / 3.0) * np.pi * n  # 2/3 of the Nyquist wavenumber
        self.keep = (np.abs(self.KX) < kcut) & (np.abs(self.KY) < kcut)
        shell = np.maximum(np.abs(np.fft.fftfreq(n, 1.0 / n))[:, None], np.arange(n // 2 + 1)[None, :])
        self.outer = self.keep & (shell == shell[self.keep].max())
        k = 2.0 * np.pi
        u = -np.cos(k * X) * np.sin(k * Y)
        v = np.sin(k * X) * np.cos(k * Y)
        p = -0.25 * (np.cos(2 * k * X) + np.cos(2 * k * Y))
        rho = _initial_density(p, self.c0, flow.eos)
        state = np.array([self._forward(f) for f in (rho, u, v)])
        self.dt = base_step(flow.re, flow.mach, n)
        self._snapshots = {0: state}
        self._latest = (0, state)
        self.tail = 0.0
        self._disk = _cache_file(flow)
        self._disk_latest = 0
        self._load_disk()

    def _load_disk(self):
        """Snapshots of an earlier process (a missing, partial or corrupt file is ignored)."""
        if self._disk is None or not self._disk.is_file():
            return
        try:
            with np.load(self._disk) as z:
                steps, states = z["steps"], z["states"]
            if states.shape[1:] != self._snapshots[0].shape or len(steps) != len(states):
                return
        except (OSError, ValueError, KeyError):
            return
        for k, st in zip(steps.tolist(), states):
            self._snapshots[int(k)] = st
        k = int(steps.max()) if len(steps) else 0
        if k > self._latest[0]:
            self._latest = (k, self._snapshots[k])
            self._disk_latest = k

    def _save_disk(self):
        """Write the snapshots at multiples of ``DISK_EVERY`` (atomically; a failure to write,
        e.g. a full disk, only costs the next process the march)."""
        keep = sorted(k for k in self._snapshots if k % DISK_EVERY == 0 and k > 0)
        if self._disk is None or not keep or keep[-1] <= self._disk_latest:
            return
        tmp = self._disk.with_name(f"{self._disk.stem}.{os.getpid()}.tmp.npz")
        try:
            np.savez(tmp, steps=np.array(keep), states=np.array([self._snapshots[k] for k in keep]))
            os.replace(tmp, self._disk)
            self._disk_latest = keep[-1]
        except OSError:
            tmp.unlink(missing_ok=True)

    def _forward(self, f):
        return np.fft.rfft2(f) * self.keep

    def _backward(self, fh):
        return np.fft.irfft2(fh, s=(self.n, self.n))

    def _rhs(self, s):
        """Spectral right-hand side of (rho, u, v); products in physical space, 2/3-truncated."""
        rh, uh, vh = s
        d = self._backward
        rho, u, v = d(rh), d(uh), d(vh)
        ik_x, ik_y = 1j * self.KX, 1j * self.KY
        ux, uy, vx, vy = d(ik_x * uh), d(ik_y * uh), d(ik_x * vh), d(ik_y * vh)
        rx, ry = d(ik_x * rh), d(ik_y * rh)
        lu, lv = d(-self.K2 * uh), d(-self.K2 * vh)
        a2 = _sound_speed_squared(rho, self.c0, self.flow.eos)
        inv_rho = 1.0 / rho
        drho = -(u * rx + v * ry) - rho * (ux + vy)
        du = -(u * ux + v * uy) - a2 * rx * inv_rho + self.nu * inv_rho * lu
        dv = -(u * vx + v * vy) - a2 * ry * inv_rho + self.nu * inv_rho * lv
        return np.array([self._forward(drho), self._forward(du), self._forward(dv)])

    def _rk4(self, s, h):
        k1 = self._rhs(s)
        k2 = self._rhs(s + 0.5 * h * k1)
        k3 = self._rhs(s + 0.5 * h * k2)
        k4 = self._rhs(s + h * k3)
        return s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def state(self, t: float):
        """Spectral state (rho, u, v) at time ``t`` >= 0."""
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"t: must be >= 0 and finite, got {t!r}")
        steps = int(math.floor(t / self.dt * (1.0 + 1e-12)))
        if steps < self._latest[0]:
            start = max(k for k in self._snapshots if k <= steps)
            n0, s = start, self._snapshots[start]
        else:
            n0, s = self._latest
        for i in range(n0, steps):
            s = self._rk4(s, self.dt)
            if (i + 1) % SNAPSHOT_EVERY == 0:
                self._check_resolved(s, (i + 1) * self.dt)  # fail early, not after the whole march
                self._snapshots[i + 1] = s
        if steps >= self._latest[0]:
            self._latest = (steps, s)
            self._save_disk()
        rest = t - steps * self.dt
        if rest > 1e-14 * self.dt:
            s = self._rk4(s, rest)
        if not np.all(np.isfinite(s)):
            raise FloatingPointError(f"weakly-compressible Taylor-Green reference (Re {self.flow.re:g}, "
                                     f"Ma {self.flow.mach:g}) went unstable before t = {t:g}")
        self._check_resolved(s, t)
        return s

    def _check_resolved(self, s, t):
        uh = np.abs(s[1:]).max(axis=0)
        tail = float(uh[self.outer].max() / uh.max())
        self.tail = max(self.tail, tail)
        if tail > TAIL_TOLERANCE:
            raise Unresolved(f"weakly-compressible Taylor-Green reference not resolved at t = {t:g} with "
                             f"{self.n} modes (outer-band coefficient {tail:.1e} of the largest, tolerance "
                             f"{TAIL_TOLERANCE:g}): use more modes, or run the case with --reference none")

    def _evaluate(self, fh, pos):
        """Trigonometric interpolant of the truncated coefficients ``fh`` at points ``pos``."""
        rows = np.flatnonzero(self.keep[:, 0])
        cols = np.flatnonzero(self.keep[0, :])
        c = fh[np.ix_(rows, cols)] * np.where(cols == 0, 1.0, 2.0)[None, :]
        ex = np.exp(1j * np.outer(pos[:, 0], self.KX[rows, 0]))
        ey = np.exp(1j * np.outer(pos[:, 1], self.KY[0, cols]))
        return np.real(np.einsum("pa,pa->p", ex @ c, ey)) / (self.n * self.n)

    def velocity(self, pos, t: float) -> np.ndarray:
        """Velocity (N x 2) of the weakly-compressible flow at points ``pos`` (N x 2) and ``t``."""
        s = self.state(t)
        pos = np.asarray(pos, dtype=float)
        return np.column_stack([self._evaluate(s[1], pos), self._evaluate(s[2], pos)])

    def density(self, pos, t: float) -> np.ndarray:
        s = self.state(t)
        return self._evaluate(s[0], np.asarray(pos, dtype=float))


@lru_cache(maxsize=8)
def solution(re: float, mach: float, eos: str = "linear", modes: int = MODES) -> Solution:
    """The (cached) ``Solution`` of one flow: runs of the same Re, Ma and EOS share it."""
    return Solution(WeaklyCompressibleTaylorGreen(float(re), float(mach), eos, int(modes)))


def reference_velocity(re: float, mach: float, eos: str, pos, t: float) -> np.ndarray:
    """Velocity of the weakly-compressible flow at ``pos`` and ``t``, with as many modes as it
    needs: from ``MODES`` up by 1.5x while the outermost shell is above ``TAIL_TOLERANCE``
    (``Unresolved`` beyond ``MAX_MODES``)."""
    modes = MODES
    while True:
        try:
            return solution(re, mach, eos, modes).velocity(pos, t)
        except Unresolved:
            if modes >= MAX_MODES:
                raise
            modes = min(MAX_MODES, 2 * int(round(0.75 * modes)))
