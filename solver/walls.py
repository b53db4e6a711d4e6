"""Solid walls by mirror ghost particles (the lecture's "ghost fluid", Colagrossi & Landrini 2003).

Each flat wall mirrors the fluid particles within reach of it (one kernel support plus the
neighbour skin) to its other side. Sources are chosen when the neighbour list is rebuilt and
their ghosts are recomputed from the fluid at every right-hand side, so ghosts move with the
fluid exactly as the skin argument of the neighbour list assumes. Walls are applied in order,
each to the fluid and to the ghosts of the walls before it, which gives the corner ghosts.

Ghost values (``r_g`` the mirror of ``r_i``, ``n`` the wall normal into the fluid):
- velocity: free-slip reverses the normal component (``u_g = u_i - 2 (u_i.n) n``); no-slip
  reverses both (``u_g = -u_i``, a wall at rest);
- pressure: ``p_g = p_i + rho0 g . (r_g - r_i)``, the hydrostatic extrapolation (Marrone et al.
  2011): a hydrostatic fluid state sees a hydrostatic ghost state, so the wall holds it with no
  spurious force. Plain mirroring (``p_g = p_i``) would leave a pressure jump of
  ``2 rho0 g d`` across the wall and push the first layer away. Density from the inverse EOS;
  mass and volume are the source's.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass(frozen=True)
class Wall:
    """A flat wall ``x[axis] = position``; ``fluid_side`` is +1 when the fluid lies at larger
    coordinates (a bottom wall, a left wall), -1 otherwise."""

    axis: int
    position: float
    fluid_side: int = 1

    def __post_init__(self):
        import math
        import numbers

        if isinstance(self.axis, (bool, np.bool_)) or self.axis not in (0, 1):
            raise ValueError(f"wall axis must be 0 or 1, got {self.axis!r}")
        if isinstance(self.fluid_side, (bool, np.bool_)) or self.fluid_side not in (1, -1):
            raise ValueError(f"wall fluid_side must be +1 or -1, got {self.fluid_side!r}")
        if (isinstance(self.position, (bool, np.bool_)) or not isinstance(self.position, numbers.Real)
                or not math.isfinite(self.position)):
            raise ValueError(f"wall position must be a finite number, got {self.position!r}")

    def distance(self, pos):
        """Signed distance of points from the wall, positive on the fluid side."""
        return self.fluid_side * (pos[:, self.axis] - self.position)


@dataclass(frozen=True)
class MirrorWalls:
    """A set of flat walls with one boundary condition: ``kind`` is 'free-slip' or 'no-slip'."""

    walls: tuple
    kind: str = "free-slip"
    kinds: ClassVar[tuple] = ("free-slip", "no-slip")  # the boundary conditions (solver.registry lists them)

    def __post_init__(self):
        if self.kind not in self.kinds:
            raise ValueError(f"walls: kind must be {' or '.join(map(repr, self.kinds))}, got {self.kind!r}")
        if not self.walls:
            raise ValueError("walls: give at least one Wall (or pass walls=None for no walls)")
        if not all(isinstance(w, Wall) for w in self.walls):
            raise ValueError(f"walls: every entry must be a Wall, got {self.walls!r}")

    def select_sources(self, pos, reach):
        """For each wall in order, the indices (into fluid + earlier ghosts) to mirror."""
        sources = []
        current = pos
        for w in self.walls:
            d = w.distance(current)
            idx = np.flatnonzero((d >= 0.0) & (d < reach))
            sources.append(idx)
            current = np.concatenate([current, self._mirror_pos(w, current[idx])])
        return sources

    @staticmethod
    def _mirror_pos(w, pos):
        g = pos.copy()
        g[:, w.axis] = 2.0 * w.position - g[:, w.axis]
        return g

    def _mirror_vel(self, w, vel):
        g = vel.copy()
        if self.kind == self.kinds[0]:  # free slip: only the normal component is mirrored
            g[:, w.axis] = -g[:, w.axis]
        else:
            g = -g
        return g

    def extend_positions(self, sources, pos):
        """Fluid positions followed by the ghosts', in wall order."""
        for w, idx in zip(self.walls, sources):
            pos = np.concatenate([pos, self._mirror_pos(w, pos[idx])])
        return pos

    def extend_velocities(self, sources, vel):
        for w, idx in zip(self.walls, sources):
            vel = np.concatenate([vel, self._mirror_vel(w, vel[idx])])
        return vel

    def extend_copy(self, sources, a):
        """A per-particle quantity the ghosts copy from their sources (mass, volume, the
        density gradient of a hydrostatic profile)."""
        for idx in sources:
            a = np.concatenate([a, a[idx]])
        return a

    def extend_pressure(self, sources, pos_all, p, rho0_g):
        """``p_g = p_i + rho0 g . (r_g - r_i)`` (hydrostatic extrapolation); ``rho0_g`` is the
        body-force vector times rho0 (zeros without gravity: plain mirroring)."""
        n = len(p)
        for idx in sources:
            ghost_pos = pos_all[n : n + len(idx)]
            p = np.concatenate([p, p[idx] + (ghost_pos - pos_all[idx]) @ rho0_g])
            n += len(idx)
        return p

    def check_inside(self, pos):
        """Index of the first particle on the wrong side of a wall, or -1."""
        for w in self.walls:
            bad = np.flatnonzero(w.distance(pos) < 0.0)
            if bad.size:
                return int(bad[0])
        return -1
