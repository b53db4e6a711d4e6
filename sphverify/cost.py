"""The cost of a run, estimated before any work (particles, memory, time step, steps, hours)
from a probe of the case's setup at a small resolution, and the refusal of a run past the
documented limits. Above the case protocol (the probe runs ``Case.setup``), below the drivers."""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from solver import registry
from sphverify.cases.base import checked_setup
from sphverify.config import RUN_OPTION_BY_NAME, ConfigError, RunConfig

# --------------------------------------------------------------------------------------------
# Cost of a run, estimated before any work (particles, memory, steps, time)

# Documented limits; past any of them a run is refused unless the caller allows large runs
# (``--allow-large`` or SPHVERIFY_ALLOW_LARGE=1).
# explicit viscous models that act through the case's physical viscosity mu: with mu = 0 they
# are no-ops a user would not have asked for (mg, the default, is left alone)
PHYSICAL_VISCOSITY_MODELS = tuple(n for n, e in registry.viscosities.items()
                                  if e.is_physical_viscosity and n != RUN_OPTION_BY_NAME["viscosity"].default)
MAX_PARTICLES = 4_000_000
MAX_STEPS = 1_000_000
MAX_HOURS = 24.0  # estimated wall time on one thread
# steps of a reference solution a case marches beside the run (Case.reference_cost): the
# Taylor-Green weakly-compressible reference at 48 modes, about 7 minutes (2.2 ms per step)
MAX_REFERENCE_STEPS = 200_000
MAX_MEMORY_FRACTION = 0.5  # of the memory available when the run starts
ALLOW_LARGE_ENV = "SPHVERIFY_ALLOW_LARGE"
# Memory and time per particle, measured on this 2-core machine (scheme 5 + MG, RK4, 1 thread,
# Taylor-Green res 300 -> 600, marginal peak RSS): 556 B/particle at h/dx 1.5 (53-wide neighbour
# rows), 1864 B at h/dx 3 (188-wide rows); 1.9 / 7.1-10.7 us per particle-step. The model
# BYTES_BASE + BYTES_PER_SLOT * width (830 / 2180 B) and US_PER_SLOT * width per 4 RHS
# (2.7 / 9.4 us) is conservative on both.
BYTES_BASE = 300
BYTES_PER_SLOT = 10
US_PER_SLOT_PER_RHS = 0.05 / 4
PROBE_RESOLUTION = 16


def allow_large_from_env() -> bool:
    return os.environ.get(ALLOW_LARGE_ENV, "").strip().lower() in ("1", "true", "yes")


@dataclass(frozen=True)
class RunCost:
    particles: int
    neighbour_width: int
    memory_bytes: int
    dt: float
    steps: int
    hours: float

    def describe(self) -> str:
        return (f"about {self.particles:,} particles, {self.memory_bytes / 1e9:.2g} GB, {self.steps:,} steps "
                f"(dt {self.dt:.3g}), {self.hours:.3g} h on one thread")


def _available_memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


_PROBES: dict = {}
# the last probe's Setup when the probe was the run's own configuration (resolution <= the probe
# resolution, no perturbation): taken once by runner.build_simulation instead of a second setup
_PROBE_SETUP: dict = {}


def _setup_key(case, config) -> tuple:
    return (id(case), json.dumps(config.options, sort_keys=True, default=str),
            json.dumps(config.case_params, sort_keys=True, default=str))


def take_probe_setup(case, config):
    """The cost probe's Setup of exactly ``config`` (once), else None."""
    return _PROBE_SETUP.pop(_setup_key(case, config), None)


def _probe(case, config: "RunConfig"):
    """Particles per resolution^2, h*resolution, c0, nu and body-force magnitude of the case,
    from its setup at a small resolution (a few ms; cached per configuration without resolution)."""
    opts = {k: v for k, v in config.options.items()
            if k not in ("resolution", "t_end", "n_outputs", "cfl", "integrator", "threads", "snapshots", "seed")}
    key = (case.name, id(case), json.dumps(opts, sort_keys=True, default=str),
           json.dumps(config.case_params, sort_keys=True, default=str))
    if key not in _PROBES:
        res = min(int(config.resolution), PROBE_RESOLUTION)
        probe = RunConfig(case.name, {**config.options, "resolution": res, "perturbation": 0.0},
                          dict(config.case_params))
        setup = checked_setup(case, probe)
        _PROBE_SETUP.clear()
        if probe.options == config.options:  # the run itself: build_simulation reuses this setup
            _PROBE_SETUP[_setup_key(case, config)] = setup

        pos = setup.particles.pos
        rmax = float(np.max(np.hypot(pos[:, 0], pos[:, 1])))
        force = setup.body_force.magnitude(rmax) if setup.body_force is not None else 0.0
        # every material viscosity (registry trait) sets the viscous time-step limit
        nu = setup.viscosity_mu / setup.rho0 if registry.is_physical_viscosity(config.viscosity) else 0.0
        _PROBES[key] = (len(pos) / res**2, setup.h * res, float(setup.c0), float(nu), float(force), rmax,
                        float(setup.viscosity_mu), bool(setup.walls))
    return _PROBES[key]


def estimate_cost(case, config: "RunConfig") -> RunCost:
    """Particles, memory, time step, steps and single-thread time of ``config`` (the solver's
    own time-step rules: acoustic, viscous 0.125 h^2/nu, body force 0.25 sqrt(h/|f|))."""
    per_res2, h_res, c0, nu, force = _probe(case, config)[:5]
    res = int(config.resolution)
    n = int(math.ceil(per_res2 * res * res))
    h = h_res / res
    kernel = registry.kernels[config.kernel].cls
    integ = registry.integrators[config.integrator].cls
    cfl = config.cfl if config.cfl is not None else integ.default_cfl
    dts = [cfl * h / c0] if c0 > 0 else []
    if nu > 0:
        dts.append(0.125 * h * h / nu)
    if force > 0:
        dts.append(0.25 * math.sqrt(h / force))
    dt = min(dts) if dts else math.inf
    # the solver's step count (Simulation.output_plan): whole steps of dt, and a last partial
    # one to t_end; outputs never change it
    steps = max(1, math.ceil(config.t_end / dt * (1 - 1e-9))) if math.isfinite(dt) and dt > 0 else 0
    reach = (kernel.support + (0.5 if config.skin is None else config.skin)) * config.hdx
    width = int(1.25 * math.pi * reach * reach) + 8
    memory = n * (BYTES_BASE + BYTES_PER_SLOT * width)
    rhs = integ.rhs_per_step
    hours = n * steps * rhs * width * US_PER_SLOT_PER_RHS * 1e-6 / 3600.0
    return RunCost(particles=n, neighbour_width=width, memory_bytes=int(memory), dt=float(dt), steps=int(steps),
                   hours=float(hours))


def check_with_walls(case, config: "RunConfig", has_walls: bool, prefix: str = "") -> None:
    """The combinations the solver refuses only when it is built (solver.simulation), checked
    here before any work: options that need a periodic or free set on a case with walls."""
    if not has_walls:
        return
    refused = [("mass_init", "volume-matrix", config.mass_init == "volume-matrix",
                "the ghost masses mirror the fluid's"),
               ("momentum_projection", "on", config.momentum_projection == "on",
                "the walls exchange momentum with the fluid"),
               ("shift_taylor_order", "2", config.shift_taylor_order == 2, "the Hessian pass has no ghost values"),
               ("laplacian_order", "4", config.laplacian_order == 4,  # validate: only its taker has 4
                "its second pass would need a wall condition for lap u")]
    for name, value, bad, why in refused:
        if bad:
            raise ConfigError(f"{prefix}--{name.replace('_', '-')}: {value} is not available for case {case.name}, "
                              f"which has walls ({why})")


def default_outputs_within_steps(case, config: "RunConfig") -> "RunConfig":
    """The default ``n_outputs`` lowered to the number of whole time steps in ``t_end`` when
    a short run has fewer steps than outputs (an explicit ``n_outputs`` is checked instead:
    output times do not shrink the step). ``sphverify run`` and the sweep both apply it."""
    dt = estimate_cost(case, config).dt
    most = max(1, math.floor(config.t_end / dt * (1 + 1e-9))) if math.isfinite(dt) and dt > 0 else config.n_outputs
    return config if most >= config.n_outputs else config.replace(case, n_outputs=most)


def check_cost(case, config: "RunConfig", allow_large: bool = False, where: str = "") -> RunCost:
    """Refuse, before any work, a run whose output times are closer than its time step
    (output times never shrink the step) or that passes a documented limit (MAX_PARTICLES,
    MAX_STEPS, MAX_HOURS, MAX_MEMORY_FRACTION of the available memory) unless
    ``allow_large``; the message has the estimate and the override."""
    cost = estimate_cost(case, config)
    prefix = f"{where}: " if where else ""
    if config.viscosity in PHYSICAL_VISCOSITY_MODELS and _probe(case, config)[6] == 0.0:
        raise ConfigError(f"{prefix}--viscosity: {config.viscosity} discretises the physical viscosity, and case "
                          f"{case.name} is inviscid with these parameters (mu = 0): it would change nothing; use "
                          "--viscosity none (or artificial)")
    check_with_walls(case, config, _probe(case, config)[7], prefix)
    interval = config.t_end / config.n_outputs
    if interval < cost.dt * (1 - 1e-9):
        most = max(1, int(config.t_end / cost.dt))
        raise ConfigError(
            f"{prefix}--n-outputs: {config.n_outputs} outputs over t_end {config.t_end:g} are {interval:.3g} apart, "
            f"less than the time step {cost.dt:.3g}; at most {most} (output times do not shrink the time step)")
    if allow_large or allow_large_from_env():
        return cost
    override = f"pass --allow-large (or set {ALLOW_LARGE_ENV}=1) to run it anyway"
    if cost.particles > MAX_PARTICLES:
        raise ConfigError(f"{prefix}--resolution: {config.resolution} gives {cost.describe()}; above the limit of "
                          f"{MAX_PARTICLES:,} particles; {override}")
    avail = _available_memory_bytes()
    if avail is not None and cost.memory_bytes > MAX_MEMORY_FRACTION * avail:
        raise ConfigError(f"{prefix}--resolution: {config.resolution} needs {cost.describe()}; more than "
                          f"{MAX_MEMORY_FRACTION:.0%} of the {avail / 1e9:.3g} GB available; {override}")
    if cost.steps > MAX_STEPS:
        raise ConfigError(f"{prefix}time step: {cost.describe()}; above the limit of {MAX_STEPS:,} steps "
                          f"(check --t-end, --cfl and the case's parameters, e.g. --mach); {override}")
    if cost.hours > MAX_HOURS:
        raise ConfigError(f"{prefix}cost: {cost.describe()}; above the limit of {MAX_HOURS:g} h; {override}")
    reference = case.reference_cost(config) if hasattr(case, "reference_cost") else None
    if reference is not None and reference[0] > MAX_REFERENCE_STEPS:
        raise ConfigError(f"{prefix}--mach: {reference[1]} would take {reference[0]:.3g} steps to t_end "
                          f"{config.t_end:g}; above the limit of {MAX_REFERENCE_STEPS:,}; {override}")
    return cost
