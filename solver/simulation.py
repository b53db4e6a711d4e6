"""The particle system and its time loop.

``Simulation`` takes the particle layout and the physics components (``None`` = off), checks
them, builds the specialised right-hand side once, and steps the ODE state with the chosen
integrator, stopping with a ``SimulationUnstable`` diagnosis when the state goes bad.

Its jobs live in their own modules, mixed into ``Simulation``: input checks
(``solver.validation``), the state check and diagnostics (``solver.health``), particle shifting
(``solver.shifting_step``), checkpoints (``solver.checkpoints``) and the time loop
(``solver.timeloop``). What stays here (~650 lines, on purpose): the constructor, whose checks
are interleaved with the set-up they guard, the right-hand side (bindings, neighbour upkeep,
``derivatives``) and the particle state it reads.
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
from solver.integrators import Derivatives, OdeState, RungeKutta4, integrator_from_name
from solver.kernels import Kernel, WendlandC2
from solver.neighbours import Box, cell_order, max_displacement, neighbour_list
from solver.physics import (
    CentralForce,
    Gravity,
    Scheme,
    scheme_from_name,
)
from solver.checkpoints import Checkpoints
from solver.health import _CHECK_REASONS, HealthChecks, SimulationUnstable, _check_state  # noqa: F401
from solver.shifting_step import ParticleShifting
from solver.specialise import specialise
from solver.timeloop import MAX_RUN_STEPS, SNAP_FRACTION, TimeLoop  # noqa: F401
from solver.validation import _check_threads, _real, _registered, _runs_correction_terms  # noqa: F401
from solver.threads import SERIAL_BELOW_PARTICLES, ThreadTuner, available_cores, threads_for
from solver.walls import MirrorWalls


AUTO_THREADS_MIN_PARTICLES = SERIAL_BELOW_PARTICLES  # the default's threshold (solver.threads)


# default neighbour-list skin (units of h): Taylor-Green res 80, RK4 at CFL 2 with delta+
# shifting, the particles move up to 0.2 h per step; 0.3 h rebuilt 1.25 lists per step (15 % of
# the run), 0.5 h 0.78 (10 %), 1.0 h 0.42 at 13 % more time per step (longer rows)
DEFAULT_SKIN = 0.5
# reorder the particles by cell after this many lazy list rebuilds: a reordering costs a
# tenth of a rebuild (measured, Taylor-Green res 80), and particles leave their cell slowly
REORDER_AFTER_REBUILDS = 4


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


def _wrap_periodic(pos, box: Box):
    for a in range(2):
        if box.periodic[a]:
            L = box.hi[a] - box.lo[a]
            pos[:, a] = box.lo[a] + np.mod(pos[:, a] - box.lo[a], L)


class Simulation(TimeLoop, HealthChecks, ParticleShifting, Checkpoints):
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
        self.mass, q = self.scheme.density.initial(self, pos, rho0, vol0)  # the scheme's density model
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
        rho, vol = self.scheme.density.fields(self, y, pos_all, mass_all)  # the scheme's density model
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


    # ---------------------------------------------------------------- diagnostics

    def current_fields(self):
        """Particle fields of the current state, in the original particle order."""
        y = self.state
        rho, vol, p = self.fields(y)
        inv = np.empty_like(self.ids)
        inv[self.ids] = np.arange(self.n)
        return {"pos": y.pos[inv], "vel": y.vel[inv], "rho": rho[inv], "volume": vol[inv],
                "pressure": p[inv], "mass": self.mass[inv]}

    # ---------------------------------------------------------------- checkpoints


