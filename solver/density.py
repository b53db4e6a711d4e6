"""The schemes' density models (docs/schemes.md): how a scheme obtains each particle's density
and volume, and which variable it evolves. A ``Scheme`` names its model (``density_model``) and
reaches it as ``scheme.density``; ``Simulation`` asks the model for the initial masses and
evolved variable and for the fields of a state.

Each model's ``initial(sim, pos, rho0, vol0)`` returns ``(mass, q)`` (``q`` the evolved
variable, None when nothing is evolved) and ``fields(sim, y, pos_all, mass_all)`` returns
``(rho, vol)`` of the fluid particles (``pos_all``, ``mass_all`` with the wall ghosts).
``extra_pair_passes``: kernel-sum passes per right-hand side beyond the pair loop (cost).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np


def _kernel_sums(sim, pos_all, weight, n):
    out = np.empty(n)
    sim.rhs.kernel_sums(pos_all, weight, sim.nbr, sim.count, sim.lengths, sim.par, n, out)
    return out


def _summed_volume(sim, pos):
    """``V_i = 1 / sum_j W_ij`` at the initial positions (walls' ghosts included)."""
    pos_all = pos if sim.walls is None else sim.walls.extend_positions(sim._ghost_sources, pos)
    return 1.0 / _kernel_sums(sim, pos_all, np.ones(len(pos_all)), pos.shape[0])


@dataclass(frozen=True)
class Continuity:
    """rho evolved by a continuity equation (schemes 2, 5, corrected); V = m / rho."""

    name: ClassVar[str] = "continuity"
    evolved: ClassVar[str] = "rho"
    extra_pair_passes: ClassVar[int] = 0

    def initial(self, sim, pos, rho0, vol0):
        return rho0 * vol0, rho0.copy()

    def fields(self, sim, y, pos_all, mass_all):
        rho = y.q
        return rho, sim.mass / rho


@dataclass(frozen=True)
class Summation:
    """rho_i = sum_j m_j W_ij (scheme 1); masses plain or from the volume matrix."""

    name: ClassVar[str] = "summation"
    evolved: ClassVar[None] = None
    extra_pair_passes: ClassVar[int] = 1

    def initial(self, sim, pos, rho0, vol0):
        mass = rho0 * vol0 if sim.mass_init == "plain" else sim._volume_matrix_masses(pos, rho0)
        return mass, None

    def fields(self, sim, y, pos_all, mass_all):
        rho = _kernel_sums(sim, pos_all, mass_all, sim.n)
        return rho, sim.mass / rho


@dataclass(frozen=True)
class VolumeSummation:
    """V_i = 1 / sum_j W_ij (scheme 3); rho = m / V."""

    name: ClassVar[str] = "volume-summation"
    evolved: ClassVar[None] = None
    extra_pair_passes: ClassVar[int] = 1

    def initial(self, sim, pos, rho0, vol0):
        return rho0 * _summed_volume(sim, pos), None

    def fields(self, sim, y, pos_all, mass_all):
        vol = 1.0 / _kernel_sums(sim, pos_all, np.ones(len(pos_all)), sim.n)
        return sim.mass / vol, vol


@dataclass(frozen=True)
class VolumeEvolved:
    """V evolved, dV/dt = -V^2 sum u_ij . grad W (scheme 4); rho = m / V."""

    name: ClassVar[str] = "volume-evolved"
    evolved: ClassVar[str] = "volume"
    extra_pair_passes: ClassVar[int] = 0

    def initial(self, sim, pos, rho0, vol0):
        vol_sum = _summed_volume(sim, pos)
        return rho0 * vol_sum, vol_sum.copy()

    def fields(self, sim, y, pos_all, mass_all):
        vol = y.q
        return sim.mass / vol, vol


@dataclass(frozen=True)
class VolumeShepard(VolumeEvolved):
    """V evolved as scheme 4, rho by the Shepard sum sum m_j W_ij / sum V_j W_ij (scheme 4bis)."""

    name: ClassVar[str] = "volume-shepard"
    extra_pair_passes: ClassVar[int] = 2

    def fields(self, sim, y, pos_all, mass_all):
        vol = y.q
        vol_all = vol if sim.walls is None else sim.walls.extend_copy(sim._ghost_sources, vol)
        num = _kernel_sums(sim, pos_all, mass_all, sim.n)
        den = _kernel_sums(sim, pos_all, vol_all, sim.n)
        return num / den, vol


DENSITY_MODELS = {m.name: m() for m in (Continuity, Summation, VolumeSummation, VolumeEvolved, VolumeShepard)}
