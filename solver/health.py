"""The health of a run: the state checked after every step (``SimulationUnstable`` with a
diagnosis), the diagnostics (energies, powers, momenta) and the pair count."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from solver.physics import CentralForce, Gravity


class SimulationUnstable(RuntimeError):
    """Raised when the state goes bad; ``diagnosis`` holds step, time, particle and quantity."""

    def __init__(self, diagnosis: dict):
        self.diagnosis = diagnosis
        d = diagnosis
        super().__init__(
            f"unstable at step {d['step']} (t = {d['time']:.6g}): particle {d['particle']} at "
            f"({d['x']:.6g}, {d['y']:.6g}): {d['quantity']} = {d['value']:.6g} ({d['reason']})"
        )


@njit(cache=True)
def _check_state(pos, vel, rho, rho_lo, rho_hi, speed_max):
    """First bad particle: (code, index, value). Codes: 1 position non-finite, 2 velocity
    non-finite, 3 density non-finite, 4 density outside [rho_lo, rho_hi], 5 speed above
    ``speed_max`` (the sound speed: a weakly-compressible run has left its regime)."""
    n = pos.shape[0]
    for i in range(n):
        if not (math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1])):
            return 1, i, pos[i, 0] + pos[i, 1]
        if not (math.isfinite(vel[i, 0]) and math.isfinite(vel[i, 1])):
            return 2, i, vel[i, 0] + vel[i, 1]
        if not math.isfinite(rho[i]):
            return 3, i, rho[i]
        if rho[i] < rho_lo or rho[i] > rho_hi:
            return 4, i, rho[i]
        s = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2)
        if s > speed_max:
            return 5, i, s
    return 0, -1, 0.0


_CHECK_REASONS = {
    1: ("position", "non-finite"),
    2: ("velocity", "non-finite"),
    3: ("density", "non-finite"),
    4: ("density", "outside the accepted band"),
    5: ("speed", "above the speed of sound"),
    6: ("position", "crossed a wall"),
    7: ("position", "left the domain"),
}



class HealthChecks:
    """``Simulation``'s state check and diagnostics (a mixin: it reads the simulation's fields)."""

    def check(self):
        """Stop with a diagnosis if the state has gone bad (cheap: one pass over particles)."""
        y = self.state
        if y.q is None:
            rho = self.fields(y)[0]
        elif self.scheme.evolved == "rho":
            rho = y.q
        else:
            rho = self.mass / y.q
        code, i, value = _check_state(y.pos, y.vel, rho, self.rho_band[0], self.rho_band[1], self.eos.c0)
        if not code and self.walls is not None:
            i = self.walls.check_inside(y.pos)
            if i >= 0:
                code, value = 6, float(y.pos[i, 1])
        if not code:
            for a in range(2):
                if not self.box.periodic[a]:
                    out = np.flatnonzero((y.pos[:, a] < self.box.lo[a]) | (y.pos[:, a] > self.box.hi[a]))
                    if out.size:
                        code, i, value = 7, int(out[0]), float(y.pos[out[0], a])
                        break
        if code:
            quantity, reason = _CHECK_REASONS[code]
            raise SimulationUnstable({
                "step": self.step_count, "time": self.time, "particle": int(self.ids[i]),
                "x": float(y.pos[i, 0]), "y": float(y.pos[i, 1]), "quantity": quantity,
                "value": float(value), "reason": reason,
            })

    def count_pairs(self):
        """Number of (i, j) pairs inside the kernel support (for ns-per-pair figures)."""
        pos_all = self._extended(self.state)[0]
        nb = self.nbr
        total = 0
        for i in range(self.n):
            js = nb[i, : self.count[i]]
            d = pos_all[i] - pos_all[js]
            for a in range(2):
                if self.lengths[a] > 0:
                    d[:, a] -= self.lengths[a] * np.round(d[:, a] / self.lengths[a])
            total += int(np.count_nonzero((d**2).sum(1) < self.radius**2))
        return total

    def diagnostics(self):
        """Energies, powers and momenta of the current state (docs/schemes.md, "Energy")."""
        y = self.state
        rho, vol, p = self.fields(y)
        m = self.mass
        d = self.derivatives(y)
        ek = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", y.vel, y.vel)))
        ec = float(np.sum(m * self.eos.internal_energy(rho)))
        bf = self.body_force
        if isinstance(bf, Gravity):
            ep = float(np.sum(m * bf.g * y.pos[:, 1]))
        elif isinstance(bf, CentralForce):
            ep = float(np.sum(0.5 * m * bf.omega**2 * np.einsum("ij,ij->i", y.pos, y.pos)))
        else:
            ep = 0.0
        return {
            "kinetic_energy": ek,
            "internal_energy": ec,
            "potential_energy": ep,
            "viscous_dissipated_energy": y.e_visc,
            "diffusion_dissipated_energy": y.e_diff,
            "viscous_power": d.visc_power,
            "diffusion_power": d.diff_power,
            "linear_momentum_x": float(np.sum(m * y.vel[:, 0])),
            "linear_momentum_y": float(np.sum(m * y.vel[:, 1])),
            "angular_momentum": float(np.sum(m * (y.pos[:, 0] * y.vel[:, 1] - y.pos[:, 1] * y.vel[:, 0]))),
            "max_speed": float(np.sqrt(np.max(np.einsum("ij,ij->i", y.vel, y.vel)))),
            "min_density": float(rho.min()),
            "max_density": float(rho.max()),
        }
