"""A compact weakly-compressible SPH solver (2D) with the schemes of Colagrossi's lecture.

Never imports ``sphverify``; ``sphverify`` drives it.
"""
from solver.cache_guard import install as _install_cache_guard

_install_cache_guard()  # a corrupt Numba cache file is a miss, never an error

from solver.eos import LinearEOS, TaitEOS  # noqa: E402
from solver.integrators import RungeKutta4, SymplecticVerlet
from solver.kernels import CubicSpline, QuinticSpline, WendlandC2, WendlandC4, kernel_from_name, KERNELS
from solver.neighbours import Box
from solver.physics import (
    SCHEMES,
    AntuonoDiffusion,
    LaggedAntuonoDiffusion,
    ArtificialViscosity,
    CentralForce,
    CorrectedLaplacianViscosity,
    DeltaPlusShifting,
    IteratedShifting,
    Gravity,
    MolteniColagrossiDiffusion,
    MonaghanGingoldViscosity,
    MorrisViscosity,
    scheme_from_name,
)
from solver.simulation import Particles, Simulation, SimulationUnstable

__all__ = [
    "LinearEOS", "TaitEOS", "RungeKutta4", "SymplecticVerlet", "CubicSpline", "QuinticSpline",
    "WendlandC2", "WendlandC4", "kernel_from_name", "KERNELS", "Box", "SCHEMES", "AntuonoDiffusion", "LaggedAntuonoDiffusion",
    "ArtificialViscosity", "CentralForce", "DeltaPlusShifting", "Gravity", "MolteniColagrossiDiffusion",
    "MonaghanGingoldViscosity", "MorrisViscosity", "scheme_from_name", "Particles", "Simulation",
    "SimulationUnstable", "CorrectedLaplacianViscosity", "IteratedShifting",
]
