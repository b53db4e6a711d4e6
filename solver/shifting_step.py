"""Particle shifting in the time loop (delta+ and iterated shifting): free-surface detection,
the shift and its Taylor correction of velocity and density."""
from __future__ import annotations

import math
import time

import numpy as np

from solver.integrators import OdeState
from solver.physics import DeltaPlusShifting, IteratedShifting


class ParticleShifting:
    """``Simulation``'s particle shifting (a mixin: it reads the simulation's fields)."""

    def _timed_shift(self, y: OdeState):
        t0 = time.perf_counter()
        self._shift(y)
        self.shift_time += time.perf_counter() - t0
        return y

    def surface_terms(self, y: OdeState | None = None):
        """``(div_r, moment, shift_sum)`` of the current state, or of ``y`` (see
        ``rhs_template.surface_and_shifting_terms``)."""
        y = self.state if y is None else y
        pos_all = self._extended(y)[0]
        vol = self.fields(y)[1]
        if self.walls is not None:
            vol = self.walls.extend_copy(self._ghost_sources, vol)
        n = self.n
        div_r, moment, shift = np.empty(n), np.empty((n, 2)), np.empty((n, 2))
        sh = self.shifting or DeltaPlusShifting()
        w_dx = self.kernel.normalisation / self.h**2 * type(self.kernel).shape(self.dx / self.h)
        self.rhs.surface_and_shifting_terms(pos_all, vol, self.nbr, self.count, self.lengths, self.par, n,
                                            w_dx, sh.R, sh.n, div_r, moment, shift)
        return div_r, moment, shift

    def free_surface_flags(self, threshold=1.5):
        """Free-surface particles by the position-divergence criterion of Lee et al. (2008):
        ``div r < 1.5`` in 2D (``div r = 2`` inside the fluid)."""
        return self.surface_terms()[0] < threshold

    def shift_gradients(self, y: OdeState | None = None):
        """Corrected gradients at the current state of what a shift carries along: the
        velocity components and the evolved variable (``renormalised_gradient``:
        ``L_i sum_j (f_j - f_i) grad_i W_ij V_j``, exact for linear fields)."""
        y = self.state if y is None else y
        pos_all, vel_all, rho, vol = self.pair_inputs(y)[:4]
        n, R = self.n, self.rhs
        out = []
        fields = [np.ascontiguousarray(vel_all[:, 0]), np.ascontiguousarray(vel_all[:, 1])]
        if y.q is not None:
            fields.append(rho if self.scheme.evolved == "rho" else vol)
        for f in fields:
            g = np.empty((n, 2))
            R.renormalised_gradient(pos_all, f, vol, self.nbr, self.count, self.lengths, self.par, n, g)
            out.append(g)
        return out

    def shift_hessians(self, grads, y: OdeState | None = None):
        """Symmetrised corrected Hessians ``H_i[a, b] = <d/dx_b <d phi/dx_a>>`` of the fields of
        ``shift_gradients`` (``grads``: their gradients), for the second-order Taylor correction;
        of the current state, or of ``y``."""
        y = self.state if y is None else y
        pos_all, _, _, vol = self.pair_inputs(y)[:4]
        n, R = self.n, self.rhs
        out = []
        for g in grads:
            H = np.empty((n, 2, 2))
            row = np.empty((n, 2))
            for a in range(2):
                field = np.ascontiguousarray(g[:, a])  # no ghosts: walls refuse taylor_order 2
                R.renormalised_gradient(pos_all, field, vol, self.nbr, self.count, self.lengths, self.par, n, row)
                H[:, a, :] = row
            out.append(0.5 * (H + H.transpose(0, 2, 1)))
        return out

    def _shift(self, y: OdeState | None = None):
        """Shift the particles of the current state, or of ``y``, in place (new arrays)."""
        sh = self.shifting
        y = self.state if y is None else y
        tol = getattr(sh, "tolerance", 0.0) * self.dx  # IteratedShifting only (0: fixed count)
        grads = None
        pos_old = y.pos.copy()
        self.last_shift_iterations = 0
        for _ in range(sh.iterations):
            div_r, moment, shift = self.surface_terms(y)
            if isinstance(sh, IteratedShifting):
                dr = -sh.coefficient * self.h**2 * shift
            else:
                vmax = math.sqrt(float(np.max(np.einsum("ij,ij->i", y.vel, y.vel))))
                # a displacement per step of dt = cfl h / c0: a partial step moves its fraction
                dr = -self.cfl * self._shift_scale * (vmax / self.eos.c0) * (2.0 * self.h) ** 2 * shift
            near = div_r < sh.surface_region
            if near.any():
                nrm = -moment[near]
                nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
                dr[near] -= np.einsum("ij,ij->i", dr[near], nrm)[:, None] * nrm
            cap = sh.max_fraction * self.dx
            size = np.linalg.norm(dr, axis=1)
            big = size > cap
            dr[big] *= (cap / size[big])[:, None]
            if tol > 0.0 and float(size.max(initial=0.0)) < tol:
                break  # uniform to the tolerance: this and further iterations are not applied
            if sh.correct and grads is None:  # at the positions before the first applied iteration
                grads = self.shift_gradients(y)
                if getattr(sh, "taylor_order", 1) == 2:
                    hessians = self.shift_hessians(grads, y)
            y.pos = y.pos + dr
            self.last_shift_iterations += 1
        self.shift_iterations_total = getattr(self, "shift_iterations_total", 0) + self.last_shift_iterations
        if sh.correct and grads is not None:
            d = y.pos - pos_old  # never wrapped in between: no periodic jump
            du = np.column_stack([np.einsum("ij,ij->i", grads[0], d), np.einsum("ij,ij->i", grads[1], d)])
            dq = np.einsum("ij,ij->i", grads[2], d) if y.q is not None else None
            if getattr(sh, "taylor_order", 1) == 2:
                second = [0.5 * np.einsum("ij,ijk,ik->i", d, H, d) for H in hessians]
                du += np.column_stack(second[:2])
                if y.q is not None:
                    dq += second[2]
            if self.momentum_projection:
                du -= (self.mass @ du) / self.mass.sum()
            y.vel = y.vel + du
            if y.q is not None:
                y.q = y.q + dq
