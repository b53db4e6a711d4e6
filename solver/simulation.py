"""The particle system and its time loop.

``Simulation`` takes the particle layout and the physics components (``None`` = off), checks
them, builds the specialised right-hand side once, and steps the ODE state with the chosen
integrator, stopping with a ``SimulationUnstable`` diagnosis when the state goes bad.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from solver import rhs_template as T
from solver.params import P_ETA2, pair_parameters
from solver.eos import LinearEOS, TaitEOS
from solver.integrators import Derivatives, OdeState, RungeKutta4, SymplecticVerlet, integrator_from_name
from solver.kernels import Kernel, WendlandC2
from solver.neighbours import Box, cell_order, max_displacement, neighbour_list
from solver import registry
from solver.physics import (
    CentralForce,
    DeltaPlusShifting,
    IteratedShifting,
    Gravity,
    Scheme,
    scheme_from_name,
)
from solver.specialise import specialise
from solver.threads import SERIAL_BELOW_PARTICLES, ThreadTuner, available_cores, threads_for
from solver.walls import MirrorWalls


AUTO_THREADS_MIN_PARTICLES = SERIAL_BELOW_PARTICLES  # the default's threshold (solver.threads)
# Simulation.run refuses a run of more steps (a dt of 1e-300 would otherwise loop for ever);
# 1e8 steps of the smallest run (4 particles, ~20 us a step) are half an hour
MAX_RUN_STEPS = 100_000_000
# t_end within this fraction of a step of a whole number of steps: no last partial step
SNAP_FRACTION = 1e-9


# default neighbour-list skin (units of h): Taylor-Green res 80, RK4 at CFL 2 with delta+
# shifting, the particles move up to 0.2 h per step; 0.3 h rebuilt 1.25 lists per step (15 % of
# the run), 0.5 h 0.78 (10 %), 1.0 h 0.42 at 13 % more time per step (longer rows)
DEFAULT_SKIN = 0.5
# reorder the particles by cell after this many lazy list rebuilds: a reordering costs a
# tenth of a rebuild (measured, Taylor-Green res 80), and particles leave their cell slowly
REORDER_AFTER_REBUILDS = 4


class SimulationUnstable(RuntimeError):
    """Raised when the state goes bad; ``diagnosis`` holds step, time, particle and quantity."""

    def __init__(self, diagnosis: dict):
        self.diagnosis = diagnosis
        d = diagnosis
        super().__init__(
            f"unstable at step {d['step']} (t = {d['time']:.6g}): particle {d['particle']} at "
            f"({d['x']:.6g}, {d['y']:.6g}): {d['quantity']} = {d['value']:.6g} ({d['reason']})"
        )


@dataclass
class Particles:
    """Structure of arrays of the initial particle set. ``volume`` is the geometric volume
    (dx^2 on a lattice), ``rho`` the initial density (from the inverse EOS)."""

    pos: np.ndarray
    vel: np.ndarray
    rho: np.ndarray
    volume: np.ndarray

    def __post_init__(self):
        for name in ("pos", "vel", "rho", "volume"):
            value = getattr(self, name)
            try:
                value = np.asarray(value)
            except (ValueError, TypeError):
                raise ValueError(f"particles: {name} must be an array of real numbers") from None
            if value.dtype.kind not in "biuf":  # complex would lose its imaginary part, objects fail later
                raise ValueError(f"particles: {name} must hold real numbers, got dtype {value.dtype}")
            setattr(self, name, value)
        self.pos = np.ascontiguousarray(self.pos, dtype=np.float64)
        self.vel = np.ascontiguousarray(self.vel, dtype=np.float64)
        if self.pos.ndim != 2:
            raise ValueError(f"particles: pos and vel must have shape (n, 2), got {self.pos.shape}, {self.vel.shape}")
        n = self.pos.shape[0]
        for name in ("rho", "volume"):
            if getattr(self, name).shape not in ((), (n,)):
                raise ValueError(f"particles: {name} must be one number or one per particle ({n}), got shape "
                                 f"{getattr(self, name).shape}")
        self.rho = np.ascontiguousarray(np.broadcast_to(self.rho, (n,)), dtype=np.float64)
        self.volume = np.ascontiguousarray(np.broadcast_to(self.volume, (n,)), dtype=np.float64)
        if self.pos.shape != (n, 2) or self.vel.shape != (n, 2):
            raise ValueError(f"particles: pos and vel must have shape (n, 2), got {self.pos.shape}, {self.vel.shape}")
        if n < 2:
            raise ValueError(f"particles: need at least 2 particles, got {n}")
        for name in ("pos", "vel", "rho", "volume"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"particles: {name} contains non-finite values")
        if np.any(self.rho <= 0) or np.any(self.volume <= 0):
            raise ValueError("particles: rho and volume must be > 0")

    @property
    def n(self):
        return self.pos.shape[0]


# body forces are serial: an O(n) loop is cheaper than waking the thread pool
@njit(cache=True)
def _body_force_gravity(acc, g, n):
    for i in range(n):
        acc[i, 1] -= g


@njit(cache=True)
def _body_force_central(acc, pos, omega2, n):
    for i in range(n):
        acc[i, 0] -= omega2 * pos[i, 0]
        acc[i, 1] -= omega2 * pos[i, 1]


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


def _wrap_periodic(pos, box: Box):
    for a in range(2):
        if box.periodic[a]:
            L = box.hi[a] - box.lo[a]
            pos[:, a] = box.lo[a] + np.mod(pos[:, a] - box.lo[a], L)


def _real(name, value, what="a finite number"):
    """``value`` as a float if it is a finite real number (not a bool, str or NaN), else a
    ValueError naming the argument."""
    import numbers

    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def _check_threads(threads):
    """An explicit thread count: an integer in [1, the Numba threads available]."""
    import numbers

    limit = numba.config.NUMBA_NUM_THREADS
    if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, numbers.Integral) or not 1 <= threads <= limit:
        raise ValueError(f"threads: expected an integer in [1, {limit}] (the Numba threads available), got {threads!r}")


def _registered(kind: str, component) -> bool:
    """Whether ``component`` is a registered component of ``kind`` (solver.registry)."""
    try:
        return registry.entry_of(component).kind == kind
    except ValueError:
        return False


def _runs_correction_terms(viscosity) -> bool:
    """Whether a viscosity needs the corrected loop's pre-pass (its registry entry says so)."""
    return viscosity is not None and "correction_terms" in registry.entry_of(viscosity).prepasses


class Simulation:
    """A weakly-compressible SPH run.

    Parameters (keyword-only; ``None`` switches a component off):
      particles      initial ``Particles``
      box            ``Box`` (periodic flags per axis)
      h              smoothing length
      scheme         scheme name ('1', '2', '3', '4', '4bis', '5') or ``Scheme``
      kernel         ``Kernel`` (default ``WendlandC2()``)
      eos            ``LinearEOS`` or ``TaitEOS``
      viscosity      ``MonaghanGingoldViscosity``, ``MorrisViscosity``, ``ArtificialViscosity`` or None
      diffusion      ``MolteniColagrossiDiffusion``, ``AntuonoDiffusion`` or None (schemes 2, 5)
      body_force     ``Gravity``, ``CentralForce`` or None
      integrator     'rk4' or 'symplectic'
      cfl            acoustic CFL, ``dt <= cfl h / c0`` (default per integrator)
      viscous_factor ``dt <= viscous_factor h^2 / nu`` (0.125, Morris et al. 1997)
      force_factor   ``dt <= force_factor sqrt(h / |f|)`` (0.25, Monaghan 1992)
      mass_init      scheme 1 only: 'plain' (m = rho V0) or 'volume-matrix' ([W] m = rho0)
      skin           neighbour-list skin in units of h (a list serves every evaluation until a
                     particle has moved skin/2 since it was built); 0 rebuilds the list at every
                     evaluation; None: ``DEFAULT_SKIN``, less where a small periodic box needs it
      density_band   accepted rho/rho0 range; leaving it stops the run
      walls          ``MirrorWalls`` (mirror ghost particles) or None
      shifting       ``DeltaPlusShifting``, ``IteratedShifting`` or None (off)
      kernel_correction  first-order kernel-gradient correction ``L_i grad_i W_ij`` in the
                     momentum and evolution terms; None = the scheme's default (on for the
                     corrected scheme; refused for the lecture's schemes, docs/corrected_scheme.md)
      momentum_projection  remove the mass-weighted mean of the pair accelerations and of the
                     shifting's velocity correction, so that a scheme whose pair terms are not
                     antisymmetric keeps sum m u to round-off (periodic or free sets; no walls)
      threads        Numba threads (default ``solver.threads.threads_for``: 1 below
                     AUTO_THREADS_MIN_PARTICLES particles, else the cores left free)
    """

    def __init__(self, *, particles: Particles, box: Box, h: float, scheme="5", kernel: Kernel | None = None,
                 eos=None, viscosity=None, diffusion=None, body_force=None, integrator=RungeKutta4.name,
                 cfl=None, viscous_factor=0.125, force_factor=0.25, dt=None, mass_init="plain",
                 skin=None, density_band=(0.5, 1.5), threads=None, walls=None, shifting=None,
                 kernel_correction=None, momentum_projection=False):
        if not isinstance(particles, Particles):
            raise ValueError(f"particles: expected a Particles instance, got {type(particles).__name__}")
        if not isinstance(box, Box):
            raise ValueError(f"box: expected a Box instance, got {type(box).__name__}")
        h = _real("h", h, "a finite smoothing length > 0")
        for name, value in (("viscous_factor", viscous_factor), ("force_factor", force_factor)):
            _real(name, value, "a number in (0, 1]")
        if cfl is not None:
            _real("cfl", cfl, "a finite CFL number")
        if dt is not None:
            _real("dt", dt, "a finite time step > 0")
        if skin is not None:
            _real("skin", skin, "a finite skin >= 0 (units of h)")
        if not (isinstance(density_band, (tuple, list)) and len(density_band) == 2):
            raise ValueError(f"density_band: expected (low, high) in units of rho0, got {density_band!r}")
        lo_band = _real("density_band", density_band[0], "finite (low, high) with 0 < low < 1 < high")
        hi_band = _real("density_band", density_band[1], "finite (low, high) with 0 < low < 1 < high")
        if not 0 < lo_band < 1 < hi_band:
            raise ValueError(f"density_band: must satisfy 0 < low < 1 < high (units of rho0), got {density_band!r}")
        if threads is not None:
            _check_threads(threads)
        if kernel is not None and not isinstance(kernel, Kernel):
            raise ValueError(f"kernel: expected a Kernel instance (e.g. WendlandC2()), got {kernel!r}")
        self.scheme: Scheme = scheme if isinstance(scheme, Scheme) else scheme_from_name(scheme)
        self.kernel = kernel if kernel is not None else WendlandC2()
        if self.kernel.dim != 2:
            raise ValueError("kernel: the solver is 2D; use a kernel with dim=2")
        if eos is None or not isinstance(eos, (LinearEOS, TaitEOS)):
            raise ValueError("eos: an equation of state (LinearEOS or TaitEOS) is required")
        self.eos = eos
        self.integrator = integrator if not isinstance(integrator, str) else integrator_from_name(integrator)
        if not _registered("integrator", self.integrator):
            raise ValueError(f"integrator: expected 'rk4' or 'symplectic', got {integrator!r}")
        if viscosity is not None and not _registered("viscosity", viscosity):
            raise ValueError(f"viscosity: expected a viscosity component or None, got {viscosity!r}")
        if diffusion is not None:
            if not _registered("diffusion", diffusion):
                raise ValueError(f"diffusion: expected a density-diffusion component or None, got {diffusion!r}")
            if not self.scheme.supports_diffusion:
                raise ValueError(
                    f"diffusion: delta-SPH density diffusion is defined for schemes 2 and 5 "
                    f"(continuity), not for scheme {self.scheme.name}")
        if body_force is not None and not isinstance(body_force, (Gravity, CentralForce)):
            raise ValueError(f"body_force: expected Gravity, CentralForce or None, got {body_force!r}")
        if mass_init not in ("plain", "volume-matrix"):
            raise ValueError(f"mass_init: expected 'plain' or 'volume-matrix', got {mass_init!r}")
        if mass_init == "volume-matrix" and self.scheme.name != "1":
            raise ValueError("mass_init: 'volume-matrix' applies to scheme 1 (density summation) only")
        if not (h > 0 and math.isfinite(h)):
            raise ValueError(f"h: smoothing length must be finite and > 0, got {h!r}")
        if cfl is None:
            cfl = self.integrator.default_cfl
        if not (0 < cfl <= self.integrator.max_cfl):
            raise ValueError(
                f"cfl: must be in (0, {self.integrator.max_cfl}] for the {self.integrator.name} "
                f"integrator (its acoustic stability bound), got {cfl!r}")
        if not (0 < viscous_factor <= 1) or not (0 < force_factor <= 1):
            raise ValueError("viscous_factor/force_factor: must be in (0, 1]")
        if walls is not None and not isinstance(walls, MirrorWalls):
            raise ValueError(f"walls: expected MirrorWalls or None, got {walls!r}")
        if walls is not None and mass_init == "volume-matrix":
            raise ValueError("mass_init: 'volume-matrix' is not available with walls (ghost masses mirror the fluid)")
        if skin is not None and skin < 0:
            raise ValueError(f"skin: must be >= 0 (units of h), got {skin!r}")
        for a in range(2):  # periodic axes wrap; elsewhere the cell grid spans the particles
            if not box.periodic[a]:
                out = np.flatnonzero((particles.pos[:, a] < box.lo[a]) | (particles.pos[:, a] > box.hi[a]))
                if out.size:
                    i = int(out[0])
                    raise ValueError(
                        f"particles: particle {i} at ({particles.pos[i, 0]:.6g}, {particles.pos[i, 1]:.6g}) is "
                        f"outside the box's non-periodic axis {a}, [{box.lo[a]:g}, {box.hi[a]:g}] "
                        f"({out.size} particle{'s' if out.size > 1 else ''} outside)")
        self.particles = particles
        self.box = box
        self.h = float(h)
        self.viscosity = viscosity
        self.diffusion = diffusion
        self.body_force = body_force
        self.walls = walls
        self._ghost_sources = []
        if shifting is not None and not _registered("shifting", shifting):
            raise ValueError(f"shifting: expected DeltaPlusShifting, IteratedShifting or None, got {shifting!r}")
        self.shifting = shifting
        if kernel_correction is None:
            kernel_correction = self.scheme.corrected
        if not isinstance(kernel_correction, (bool, np.bool_)):
            raise ValueError(f"kernel_correction: expected True, False or None, got {kernel_correction!r}")
        if kernel_correction and not self.scheme.corrected:
            raise ValueError(f"kernel_correction: defined for the corrected scheme (a consistent difference-form "
                             f"gradient), not for scheme {self.scheme.name}")
        self.kernel_correction = bool(kernel_correction)
        if not isinstance(momentum_projection, (bool, np.bool_)):
            raise ValueError(f"momentum_projection: expected True or False, got {momentum_projection!r}")
        if momentum_projection and walls is not None:
            raise ValueError("momentum_projection: not with walls (the walls exchange momentum with the fluid)")
        self.momentum_projection = bool(momentum_projection)
        # the corrected loop (rhs_template.pair_forces_corrected) and its pre-pass
        self._corrected_loop = self.scheme.corrected or _runs_correction_terms(viscosity)
        self.dx = float(np.sqrt(np.mean(particles.volume)))
        self.cfl = float(cfl)
        self.viscous_factor = float(viscous_factor)
        self.force_factor = float(force_factor)
        self.mass_init = mass_init
        self.radius = self.kernel.radius(self.h)
        if skin is None:  # the default, fitted into a periodic box too small for it
            room = min([0.5 * box.length[a] for a in range(2) if box.periodic[a]] or [math.inf])
            skin = max(0.0, min(DEFAULT_SKIN, 0.99 * (room - self.radius) / self.h))
        self.skin = float(skin) * self.h
        box.check_radius(self.radius + self.skin)
        self.rho_band = (density_band[0] * eos.rho0, density_band[1] * eos.rho0)
        # explicit threads: fixed. Default: the thread policy's start (solver.threads: one
        # thread for small runs, never more than the cores other processes leave free), then a
        # ThreadTuner keeps the count whose steps are fastest under the load of the moment
        # (runs large enough to take threads at all)
        self.thread_tuner = None
        if threads:
            self.threads = int(threads)
        else:
            self.threads = threads_for(particles.n)
            most = min(available_cores(), numba.config.NUMBA_NUM_THREADS)
            if particles.n >= SERIAL_BELOW_PARTICLES and most >= 2:
                self.thread_tuner = ThreadTuner(self.threads, 1 if self.threads > 1 else most)
        if not 1 <= self.threads <= numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"threads: must be in [1, {numba.config.NUMBA_NUM_THREADS}], got {threads!r}")
        numba.set_num_threads(self.threads)
        self.mu = 0.0 if viscosity is None else viscosity.dynamic_viscosity(self.h, eos.c0, eos.rho0, 2)
        self._lagged_gradient = bool(diffusion is not None and getattr(diffusion, "lagged", False))
        if self._lagged_gradient and (self.scheme.corrected or _runs_correction_terms(viscosity)):
            raise ValueError("diffusion: the lagged Antuono gradient is built into the lecture schemes' force loop; "
                             "use 'antuono' with the corrected scheme")
        self._deconvolve_laplacian = _runs_correction_terms(viscosity) and viscosity.order == 4 \
            and self.mu > 0
        if walls is not None and getattr(shifting, "taylor_order", 1) == 2:
            raise ValueError("shifting: the second-order Taylor correction is for periodic or free sets, not with "
                             "walls (the Hessian pass has no ghost values)")
        if self._deconvolve_laplacian and walls is not None:
            raise ValueError("viscosity: the fourth-order corrected Laplacian is for periodic or free sets, not "
                             "with walls (its second pass would need a wall condition for lap u)")
        self.rhs = self._build_rhs()
        self.par = self._parameters()
        self.lengths = box.periodic_lengths()
        self.n_rhs = 0
        self.n_pairs = 0
        self.n_rebuilds = 0
        self.n_stage_rebuilds = 0  # of n_rebuilds: made lazily, within a step (no reordering)
        self._rebuilds_at_reorder = 0
        # wall time spent keeping the neighbour list (builds, reorderings) and shifting
        self.neighbour_time = 0.0
        self.shift_time = 0.0
        self._setup_state()
        self.dt = float(dt) if dt is not None else self.stable_dt()
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"dt: must be finite and > 0, got {self.dt!r}" + (
                "" if dt is not None else f" (from h {self.h:g}, c0 {self.eos.c0:g}, cfl {self.cfl:g})"))

    # ---------------------------------------------------------------- construction
    def _build_rhs(self):
        s, k = self.scheme, self.kernel
        visc = self.viscosity
        bindings = {
            "kernel_shape": type(k).shape,
            "kernel_dshape_over_q": type(k).dshape_over_q,
            "momentum_coefficient": s.momentum,
            "evolution_coefficient": s.evolution,
            "viscous_pair": type(visc).pair if visc is not None else T.viscous_pair,
            "pressure_of": type(self.eos).pressure_function,
            "HAS_EVOLUTION": s.evolved is not None,
            "HAS_VISCOSITY": visc is not None,
            "HAS_DIFFUSION": self.diffusion is not None,
            "DIFFUSION_RENORMALISED": bool(self.diffusion is not None and self.diffusion.renormalised),
            "DIFFUSION_LAGGED": self._lagged_gradient,
        }
        if self._corrected_loop:  # the lecture's builds keep their bindings (and generated module)
            bindings["HAS_KERNEL_CORRECTION"] = self.kernel_correction
            bindings["HAS_LAPLACIAN_CORRECTION"] = _runs_correction_terms(visc)
        self.bindings = bindings
        return specialise("solver.rhs_template", bindings)

    def _parameters(self):
        diff_coef = 0.0 if self.diffusion is None else self.diffusion.delta * self.h * self.eos.c0
        return pair_parameters(self.kernel, self.h, mu=self.mu, diff_coef=diff_coef, rho0=self.eos.rho0,
                               c0=self.eos.c0, background_pressure=self.eos.background_pressure)

    def _setup_state(self):
        p = self.particles
        pos = p.pos.copy()
        _wrap_periodic(pos, self.box)
        order = cell_order(pos, self.radius, np.array(self.box.lo, float), self.lengths)
        self.ids = order.astype(np.int64)
        pos = pos[order]
        vel = p.vel[order].copy()
        rho0 = p.rho[order].copy()
        vol0 = p.volume[order].copy()
        self._build_neighbours(pos)
        n = pos.shape[0]
        self.n = n
        model = self.scheme.density_model
        if model in ("volume-summation", "volume-evolved", "volume-shepard"):
            inv = np.empty(n)
            pos_all = pos if self.walls is None else self.walls.extend_positions(self._ghost_sources, pos)
            self.rhs.kernel_sums(pos_all, np.ones(len(pos_all)), self.nbr, self.count, self.lengths, self.par, n, inv)
            vol_sum = 1.0 / inv
            self.mass = rho0 * vol_sum
            q = vol_sum.copy() if model != "volume-summation" else None
        elif model == "summation":
            self.mass = rho0 * vol0 if self.mass_init == "plain" else self._volume_matrix_masses(pos, rho0)
            q = None
        else:  # continuity
            self.mass = rho0 * vol0
            q = rho0.copy()
        self.state = OdeState(pos, vel, q)
        self._integrator_cache = {}  # derivatives an integrator carries between steps (FSAL)
        self.time = 0.0
        self.step_count = 0
        self._shift_scale = 1.0  # the delta+ shift's fraction of a whole step (``step``)
        # work arrays
        self._acc = np.empty((n, 2))
        self._dq = np.zeros(n)
        self._pv = np.zeros(n)
        self._pd = np.zeros(n)
        self._grad_rho = np.zeros((n, 2))
        self._grad_rho_lagged = None  # LaggedAntuonoDiffusion: the last evaluation's gradient
        if self._corrected_loop:
            self._corr = np.zeros((n, 2, 2))
            self._grad_u = np.zeros((n, 2, 2))
            self._lap_norm = np.ones(n)
            self._pv_scratch = np.zeros(n)
            self._pd_scratch = np.zeros(n)
        if self._deconvolve_laplacian:
            self._deconvolution_ch2 = self.laplacian_deconvolution_factor()

    def _volume_matrix_masses(self, pos, rho_target):
        """Solve ``sum_j m_j W_ij = rho_i`` (the lecture's "volume matrix") so that the initial
        summation density is exactly the target density."""
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        n = pos.shape[0]
        rows = np.repeat(np.arange(n), self.count)
        cols = np.concatenate([self.nbr[i, : self.count[i]] for i in range(n)]).astype(np.int64)
        d = pos[rows] - pos[cols]
        for a in range(2):
            if self.lengths[a] > 0:
                d[:, a] -= self.lengths[a] * np.round(d[:, a] / self.lengths[a])
        r = np.hypot(d[:, 0], d[:, 1])
        w = self.kernel.w(r, self.h)
        keep = r < self.radius
        W = sp.csr_matrix((w[keep], (rows[keep], cols[keep])), shape=(n, n))
        W = W + sp.identity(n) * float(self.kernel.w(0.0, self.h))
        m = spla.spsolve(W.tocsc(), rho_target)
        if not np.all(m > 0):
            raise ValueError("mass_init: the volume-matrix solve gave non-positive masses")
        return m

    def _build_neighbours(self, pos):
        """Neighbour rows over fluid + ghosts; the ghosts' sources are fixed until the next
        rebuild (their ghosts move with them, within the skin)."""
        t0 = time.perf_counter()
        if self.walls is not None:
            self._ghost_sources = self.walls.select_sources(pos, self.radius + self.skin)
            pos = self.walls.extend_positions(self._ghost_sources, pos)
        self.nbr, self.count = neighbour_list(pos, self.radius + self.skin, self.box,
                                              getattr(self, "_max_nbr", 0))
        self._max_nbr = self.nbr.shape[1]
        self._pos_at_build = pos[: self.particles.n].copy()
        self.n_rebuilds += 1
        self.neighbour_time += time.perf_counter() - t0

    def stable_dt(self):
        """``min(cfl h / c0, viscous_factor h^2 / nu, force_factor sqrt(h / |f|))``."""
        dts = [self.cfl * self.h / self.eos.c0]
        nu = self.mu / self.eos.rho0
        if nu > 0:
            dts.append(self.viscous_factor * self.h**2 / nu)
        if self.body_force is not None:
            rmax = float(np.max(np.hypot(self.state.pos[:, 0], self.state.pos[:, 1])))
            f = self.body_force.magnitude(rmax)
            if f > 0:
                dts.append(self.force_factor * math.sqrt(self.h / f))
        return min(dts)

    # ---------------------------------------------------------------- fields and RHS
    def _ensure_neighbours(self, pos):
        """Make the neighbour list valid at ``pos``: rebuilt (without reordering the particles)
        when some particle has moved half the skin since the last build, or always with skin 0.
        Every pair-loop input passes here (``_extended``), so no evaluation -- a Runge-Kutta
        stage, a shifting iteration, a diagnostic -- reads a stale list, whatever the step
        and the shift (docs/performance.md)."""
        if self.skin == 0.0 or max_displacement(pos, self._pos_at_build, self.lengths) >= 0.5 * self.skin:
            self._build_neighbours(pos)
            self.n_stage_rebuilds += 1

    def _extended(self, y: OdeState):
        """Positions, velocities and masses of fluid + ghosts (the pair loops' j range), with
        a neighbour list valid at ``y``."""
        self._ensure_neighbours(y.pos)
        if self.walls is None:
            return y.pos, y.vel, self.mass
        src, W = self._ghost_sources, self.walls
        return (W.extend_positions(src, y.pos), W.extend_velocities(src, y.vel), W.extend_copy(src, self.mass))

    def _fluid_fields(self, y: OdeState, pos_all, mass_all):
        """Density, volume and pressure of the fluid particles by the scheme's model."""
        n, R = self.n, self.rhs
        m = self.mass
        model = self.scheme.density_model
        if model == "continuity":
            rho = y.q
            vol = m / rho
        elif model == "summation":
            rho = np.empty(n)
            R.kernel_sums(pos_all, mass_all, self.nbr, self.count, self.lengths, self.par, n, rho)
            vol = m / rho
        elif model == "volume-summation":
            inv = np.empty(n)
            R.kernel_sums(pos_all, np.ones(len(pos_all)), self.nbr, self.count, self.lengths, self.par, n, inv)
            vol = 1.0 / inv
            rho = m / vol
        elif model == "volume-evolved":
            vol = y.q
            rho = m / vol
        else:  # volume-shepard
            vol = y.q
            vol_all = vol if self.walls is None else self.walls.extend_copy(self._ghost_sources, vol)
            num = np.empty(n)
            den = np.empty(n)
            R.kernel_sums(pos_all, mass_all, self.nbr, self.count, self.lengths, self.par, n, num)
            R.kernel_sums(pos_all, vol_all, self.nbr, self.count, self.lengths, self.par, n, den)
            rho = num / den
        p = np.empty(n)
        R.pressures(rho, self.eos.rho0, self.eos.c0, self.eos.background_pressure, n, p)
        return rho, vol, p

    def fields(self, y: OdeState):
        """Density, volume and pressure of the fluid particles of state ``y``."""
        pos_all, _, mass_all = self._extended(y)
        return self._fluid_fields(y, pos_all, mass_all)

    def _gravity_rho0(self):
        if isinstance(self.body_force, Gravity):
            return np.array([0.0, -self.body_force.g * self.eos.rho0])
        return np.zeros(2)

    def pair_inputs(self, y: OdeState):
        """The arrays ``pair_forces`` reads, over fluid + ghosts: positions, velocities, density,
        volume, mass, pressure and (Antuono diffusion only) the renormalised density gradient."""
        pos_all, vel_all, mass_all = self._extended(y)
        rho, vol, p = self._fluid_fields(y, pos_all, mass_all)
        if self.walls is not None:
            W, src = self.walls, self._ghost_sources
            p = W.extend_pressure(src, pos_all, p, self._gravity_rho0())
            rho = np.concatenate([rho, self.eos.density(p[self.n:] - self.eos.background_pressure)])
            vol = W.extend_copy(src, vol)
        grad_rho = self._grad_rho
        if self._lagged_gradient and self._grad_rho_lagged is not None:
            grad_rho = self._grad_rho_lagged  # the previous evaluation's (LaggedAntuonoDiffusion)
            if self.walls is not None:
                grad_rho = self.walls.extend_copy(self._ghost_sources, grad_rho)
        elif self.diffusion is not None and self.diffusion.renormalised:
            self.rhs.renormalised_gradient(pos_all, rho, vol, self.nbr, self.count, self.lengths, self.par,
                                           self.n, grad_rho)
            if self.walls is not None:
                grad_rho = self.walls.extend_copy(self._ghost_sources, grad_rho)
        return pos_all, vel_all, rho, vol, mass_all, p, grad_rho

    def derivatives(self, y: OdeState) -> Derivatives:
        inputs = self.pair_inputs(y)
        n, R = self.n, self.rhs
        acc = np.empty((n, 2))
        dq = np.empty(n) if y.q is not None else self._dq
        if self._corrected_loop:
            pos_all, vel_all, vol = inputs[0], inputs[1], inputs[3]
            R.correction_terms(pos_all, vel_all, vol, self.nbr, self.count, self.lengths, self.par, n,
                               self._corr, self._grad_u, self._lap_norm)
            R.pair_forces_corrected(*inputs, self._corr, self._grad_u, self._lap_norm, self.nbr, self.count,
                                    self.lengths, self.par, n, acc, dq, self._pv, self._pd)
        else:
            grad_next = np.empty((n, 2)) if self._lagged_gradient else self._grad_rho
            R.pair_forces(*inputs, self.nbr, self.count, self.lengths, self.par, n, acc, dq, self._pv, self._pd,
                          grad_next)
            if self._lagged_gradient:
                self._grad_rho_lagged = grad_next
        pv_extra = 0.0
        if self._deconvolve_laplacian:
            pv_extra = self._laplacian_deconvolution(inputs, acc)
        if self.momentum_projection:
            acc -= (self.mass @ acc) / self.mass.sum()
        bf = self.body_force
        if isinstance(bf, Gravity):
            _body_force_gravity(acc, bf.g, n)
        elif isinstance(bf, CentralForce):
            _body_force_central(acc, y.pos, bf.omega**2, n)
        self.n_rhs += 1
        pv = float(self._pv.sum()) + pv_extra if self.viscosity is not None else 0.0
        pd = float(self._pd.sum()) if self.diffusion is not None else 0.0
        return Derivatives(acc, dq if y.q is not None else None, pv, pd)

    def _laplacian_deconvolution(self, inputs, acc):
        """``CorrectedLaplacianViscosity(order=4)``: add ``-c h^2 mu/rho <lap <lap u>>`` to
        ``acc`` (docs/corrected_scheme.md). Two more passes of the corrected loop with a uniform
        (zero) pressure: the first gives ``a_v = mu/rho <lap u>``, the second the same operator
        on ``a_v``. Returns the term's power ``-sum m u . term``."""
        pos_all, vel_all, rho, vol, mass_all, p, grad_rho = inputs
        n, R = self.n, self.rhs
        zero_p = np.zeros_like(p)
        scratch = np.empty(n)
        corr, grad, norm = np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty(n)
        a_v = np.empty((n, 2))
        R.correction_terms(pos_all, vel_all, vol, self.nbr, self.count, self.lengths, self.par, n, corr, grad, norm)
        R.pair_forces_corrected(pos_all, vel_all, rho, vol, mass_all, zero_p, grad_rho, corr, grad, norm, self.nbr,
                                self.count, self.lengths, self.par, n, a_v, scratch, self._pv_scratch, self._pd_scratch)
        field = a_v  # no ghosts (refused with walls)
        a_vv = np.empty((n, 2))
        R.correction_terms(pos_all, field, vol, self.nbr, self.count, self.lengths, self.par, n, corr, grad, norm)
        R.pair_forces_corrected(pos_all, field, rho, vol, mass_all, zero_p, grad_rho, corr, grad, norm, self.nbr,
                                self.count, self.lengths, self.par, n, a_vv, scratch, self._pv_scratch, self._pd_scratch)
        # a_vv = mu/rho <lap a_v>: the term is -c h^2 <lap a_v> = -c h^2 (rho/mu) a_vv
        term = (-self._deconvolution_ch2 * (rho[:n] / self.mu))[:, None] * a_vv
        acc += term
        return -float(np.sum(self.mass * np.einsum("ij,ij->i", vel_all[:n], term)))

    def laplacian_deconvolution_factor(self):
        """``c h^2 = (1/16) sum_j w r^4 / sum_j w r^2`` over the current set (mean over the
        particles), ``w = F r^2/(r^2+eta^2) V_j``: the coefficient of the corrected Laplacian's
        leading smoothing error ``c h^2 lap^2 u`` on a set with isotropic moments."""
        pos_all = self._extended(self.state)[0]
        vol = self.fields(self.state)[1]
        k, h, eta2 = self.kernel, self.h, self.par[P_ETA2]
        num = den = 0.0
        for i in range(self.n):
            js = self.nbr[i, : self.count[i]]
            d = pos_all[i] - pos_all[js]
            for a in range(2):
                if self.lengths[a] > 0:
                    d[:, a] -= self.lengths[a] * np.round(d[:, a] / self.lengths[a])
            r2 = (d**2).sum(1)
            keep = (r2 < self.radius**2) & (r2 > 0)
            r2 = r2[keep]
            F = k.grad_factor(np.sqrt(r2), h)
            w = F * r2 / (r2 + eta2) * vol[js[keep] % self.n]
            num += float(np.sum(w * r2 * r2))
            den += float(np.sum(w * r2))
        return num / den / 16.0

    # ---------------------------------------------------------------- time loop
    def _maybe_rebuild(self):
        """At the start of a step: reorder the particles by cell (and rebuild) once
        ``REORDER_AFTER_REBUILDS`` lists have been built since the last reordering, so that
        the pair loops keep reading memory nearly in order. The lists themselves are rebuilt
        lazily, by ``_ensure_neighbours``, at the first evaluation that needs it."""
        if self.skin == 0.0:
            return
        if self.n_rebuilds - self._rebuilds_at_reorder >= REORDER_AFTER_REBUILDS:
            self._rebuild_and_reorder()

    def _rebuild_and_reorder(self):
        t0 = time.perf_counter()
        y = self.state
        _wrap_periodic(y.pos, self.box)
        order = cell_order(y.pos, self.radius + self.skin, np.array(self.box.lo, float), self.lengths)
        y.pos = y.pos[order]
        y.vel = y.vel[order]
        if y.q is not None:
            y.q = y.q[order]
        self.mass = self.mass[order]
        self.ids = self.ids[order]
        if self._grad_rho_lagged is not None:
            self._grad_rho_lagged = self._grad_rho_lagged[order]
        d = self._integrator_cache.get("d")
        if d is not None:  # per-particle cached derivatives follow their particles
            self._integrator_cache["d"] = Derivatives(d.acc[order], None if d.dq is None else d.dq[order],
                                                      d.visc_power, d.diff_power)
        self.neighbour_time += time.perf_counter() - t0  # the reordering (the build adds its own)
        self._build_neighbours(y.pos)
        self._rebuilds_at_reorder = self.n_rebuilds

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

    def step(self, dt=None):
        """One step of ``self.dt``, or of ``dt`` (the run's last, partial step: ``dt < self.dt``;
        the delta+ shift, a displacement per step proportional to the step, is scaled by
        ``dt / self.dt``)."""
        t_start = time.perf_counter()
        numba.set_num_threads(self.threads)  # another Simulation in this process may have changed it
        self._maybe_rebuild()
        previous = self.state
        h = self.dt if dt is None else float(dt)
        self._shift_scale = h / self.dt
        shift_now = self.shifting is not None and (self.step_count + 1) % getattr(self.shifting, "every", 1) == 0
        if shift_now and isinstance(self.integrator, SymplecticVerlet):
            # shifted after the drift, before the step's last evaluation: that evaluation is
            # then at the final positions and serves as the next step's first kick (2 RHS per
            # step; reusing an evaluation from before a shift instead raised Taylor-Green's
            # L1 error at t = 2 from 0.0200 to 0.0272, res 40)
            self.state = self.integrator.step(self.derivatives, self.state, h, self._integrator_cache,
                                              adjust=self._timed_shift)
        else:
            self.state = self.integrator.step(self.derivatives, self.state, h, self._integrator_cache)
            if shift_now:
                self._timed_shift(self.state)
                self._integrator_cache.clear()  # the cached derivatives belong to unshifted positions
        self.step_count += 1
        # whole steps: no round-off accumulation over long runs
        self.time = self.step_count * self.dt if dt is None else self.time + h
        if self.thread_tuner is not None:
            self.threads = self.thread_tuner.record(time.perf_counter() - t_start)
        try:
            self.check()
        except SimulationUnstable:
            self.last_good_state = previous
            raise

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

    # ---------------------------------------------------------------- diagnostics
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

    def current_fields(self):
        """Particle fields of the current state, in the original particle order."""
        y = self.state
        rho, vol, p = self.fields(y)
        inv = np.empty_like(self.ids)
        inv[self.ids] = np.arange(self.n)
        return {"pos": y.pos[inv], "vel": y.vel[inv], "rho": rho[inv], "volume": vol[inv],
                "pressure": p[inv], "mass": self.mass[inv]}

    # ---------------------------------------------------------------- checkpoints
    def save_checkpoint(self, path, extra=None):
        """Everything the time loop needs to continue bit for bit (state, masses, particle
        order, neighbour list and ghost sources), written atomically (temp file + rename)."""
        import json
        import os
        import tempfile

        y = self.state
        arrays = {"pos": y.pos, "vel": y.vel, "mass": self.mass, "ids": self.ids, "nbr": self.nbr,
                  "count": self.count, "pos_at_build": self._pos_at_build}
        if y.q is not None:
            arrays["q"] = y.q
        if self._grad_rho_lagged is not None:
            arrays["grad_rho_lagged"] = self._grad_rho_lagged
        for k, idx in enumerate(self._ghost_sources):
            arrays[f"ghost_sources_{k}"] = idx
        d = self._integrator_cache.get("d")
        if d is not None:
            arrays["cache_acc"] = d.acc
            if d.dq is not None:
                arrays["cache_dq"] = d.dq
        cache_powers = (d.visc_power, d.diff_power) if d is not None else None
        meta = {"time": self.time, "step_count": self.step_count, "dt": self.dt, "e_visc": y.e_visc,
                "cache_powers": cache_powers,
                "e_diff": y.e_diff, "n_ghost_walls": len(self._ghost_sources), "n": self.n,
                "scheme": self.scheme.name, "n_rebuilds": self.n_rebuilds,
                # the reordering schedule: a resumed run must reorder at the same steps
                "rebuilds_at_reorder": self._rebuilds_at_reorder, "extra": extra or {}}
        path = os.fspath(path)
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp.npz")
        os.close(fd)
        np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)

    def load_checkpoint(self, path):
        """Restore a checkpoint of the same configuration; returns its ``extra`` payload."""
        import json

        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta["n"] != self.n or meta["scheme"] != self.scheme.name:
                raise ValueError(f"checkpoint {path}: made by a different configuration "
                                 f"(n={meta['n']}, scheme {meta['scheme']})")
            if meta["dt"] != self.dt:  # the step is the configuration's: never the checkpoint's
                raise ValueError(f"checkpoint {path}: made with the time step {meta['dt']!r}, this "
                                 f"configuration's is {self.dt!r} (a different configuration, or a "
                                 f"checkpoint from before output times stopped changing the step)")
            q = z["q"].copy() if "q" in z else None
            self.state = OdeState(z["pos"].copy(), z["vel"].copy(), q, meta["e_visc"], meta["e_diff"])
            self.mass = z["mass"].copy()
            self.ids = z["ids"].copy()
            self.nbr = z["nbr"].copy()
            self.count = z["count"].copy()
            self._max_nbr = self.nbr.shape[1]
            self._pos_at_build = z["pos_at_build"].copy()
            self._ghost_sources = [z[f"ghost_sources_{k}"].copy() for k in range(meta["n_ghost_walls"])]
            self._grad_rho_lagged = z["grad_rho_lagged"].copy() if "grad_rho_lagged" in z else None
            self._integrator_cache = {}
            if meta.get("cache_powers") is not None:
                self._integrator_cache["d"] = Derivatives(
                    z["cache_acc"].copy(), z["cache_dq"].copy() if "cache_dq" in z else None,
                    *meta["cache_powers"])
        self.time, self.step_count = meta["time"], meta["step_count"]
        self.n_rebuilds = meta["n_rebuilds"]
        self._rebuilds_at_reorder = meta.get("rebuilds_at_reorder", 0)
        return meta["extra"]

    def output_plan(self, t_end, n_outputs):
        """The steps of a run to ``t_end`` with ``n_outputs`` output intervals, from ``self.dt``
        alone (docs/output_timing.md): ``(n_full, last_dt, output_steps)``. The run takes
        ``n_full`` steps of ``dt`` and, when ``t_end`` is not a whole number of steps, one last
        partial step of ``last_dt < dt`` that ends at ``t_end`` exactly; it is the same for
        every ``n_outputs``. Output ``k`` (requested at ``k t_end / n_outputs``) is taken at the
        step end nearest that time (``output_steps[k]``, a step index; the last is ``t_end``);
        the recorded time is that step's. Refuses, before any work, output intervals shorter
        than ``dt`` (two outputs would share a step) and more than ``MAX_RUN_STEPS`` steps."""
        import numbers

        t_end = _real("t_end", t_end, "a finite end time > 0")
        if not t_end > 0:
            raise ValueError(f"t_end: must be finite and > 0, got {t_end!r}")
        if isinstance(n_outputs, (bool, np.bool_)) or not isinstance(n_outputs, numbers.Integral) or n_outputs < 1:
            raise ValueError(f"n_outputs: expected an integer >= 1 (output intervals), got {n_outputs!r}")
        n_outputs = int(n_outputs)
        dt = self.dt
        ratio = t_end / dt
        if not ratio <= MAX_RUN_STEPS:
            raise ValueError(f"dt: {dt:.3g} needs {ratio:.3g} steps to reach t_end {t_end:g}, more than the "
                             f"{MAX_RUN_STEPS:,} steps Simulation.run accepts; raise dt or lower t_end")
        n_full = math.floor(ratio)
        last_dt = t_end - n_full * dt
        if last_dt <= SNAP_FRACTION * dt:  # t_end is a whole number of steps up to round-off
            last_dt = 0.0
        n_steps = n_full + (1 if last_dt > 0.0 else 0)
        if n_steps < 1:  # t_end within round-off of 0 steps: one partial step
            n_full, last_dt, n_steps = 0, t_end, 1

        def step_time(j):
            return t_end if j == n_steps else j * dt

        steps = [0]
        for k in range(1, n_outputs):
            target = k * t_end / n_outputs
            j = min(math.floor(target / dt), n_steps)
            if j + 1 <= n_steps and abs(step_time(j + 1) - target) < abs(target - step_time(j)):
                j += 1  # the nearer step end (ties: the earlier one)
            steps.append(j)
        steps.append(n_steps)
        if any(b <= a for a, b in zip(steps, steps[1:])):
            most = max(1, math.floor(ratio * (1 + 1e-9)))
            raise ValueError(f"n_outputs: {n_outputs} outputs over t_end {t_end:g} are {t_end / n_outputs:.3g} "
                             f"apart, less than the time step {dt:.3g}; at most {most} (outputs never change "
                             f"the time step)")
        return n_full, last_dt, steps

    def run(self, t_end, n_outputs=50, observer=None, progress=None, checkpoint=None):
        """Step to ``t_end``; record diagnostics (and ``observer(sim) -> dict``) at time 0 and at
        the ``n_outputs`` step ends nearest the equally spaced times ``k t_end / n_outputs``
        (``output_plan``; the last is ``t_end`` exactly). The time step is ``self.dt`` (physics
        and CFL only): asking for more or fewer outputs never changes the trajectory. With
        ``checkpoint`` (a path), the state is saved at every output and a run finding that file
        resumes from it bit for bit. Returns ``(times, records)``, ``times`` the recorded ones."""
        import os

        n_full, last_dt, output_steps = self.output_plan(t_end, n_outputs)
        t_end = float(t_end)
        n_steps = output_steps[-1]
        at_output = set(output_steps[1:])
        plan = {"t_end": t_end, "n_outputs": int(n_outputs)}
        records = []
        times = []
        # kept on the object so that a caller catching SimulationUnstable has the series so far
        self.partial_times, self.partial_records = times, records

        def record():
            r = self.diagnostics()
            if observer is not None:
                r.update(observer(self))
            records.append(r)
            times.append(self.time)

        if checkpoint is not None and os.path.exists(checkpoint):
            extra = self.load_checkpoint(checkpoint)
            made = extra.get("plan")
            if made is not None and made != plan:
                raise ValueError(f"checkpoint {checkpoint}: made by a run to t_end {made['t_end']:g} with "
                                 f"{made['n_outputs']} outputs, not t_end {t_end:g} with {int(n_outputs)}")
            times.extend(extra["times"])
            records.extend(extra["records"])
        else:
            record()
        t0 = time.perf_counter()
        for s in range(self.step_count, n_steps):
            if s < n_full:
                self.step()
            else:  # the last, partial step to t_end (the same whatever the outputs)
                self.step(last_dt)
            if s + 1 == n_steps:
                self.time = t_end  # not n_full dt + last_dt, which may differ in the last bit
            if s + 1 in at_output:
                record()
                if checkpoint is not None:
                    self.save_checkpoint(checkpoint, {"times": list(times), "records": list(records),
                                                      "plan": plan})
            if progress is not None:
                progress(s + 1, n_steps, self.time)
        self.wall_time = time.perf_counter() - t0
        self.n_steps = n_steps
        return np.array(times), records
