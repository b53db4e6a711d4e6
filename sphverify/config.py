"""Run configuration: every option of a run, validated before any work starts.

``RunConfig`` holds the solver options common to all cases; ``case_params`` holds the case's
own physical parameters (``re``, ``amplitude``, ...), whose names, defaults and ranges the case
declares. ``RunConfig.resolved()`` is what goes into a dataset's ``config`` attribute.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from solver import registry
from solver.physics import SCHEMES  # noqa: F401 (the lecture's, re-exported)

# the component choices are the registry's (solver.registry: the one list of names)
VISCOSITY_CHOICES = registry.choices("viscosity")
DIFFUSION_CHOICES = registry.choices("diffusion")
EOS_CHOICES = ("linear", "tait")
MASS_INIT_CHOICES = ("plain", "volume-matrix")
WALL_CHOICES = registry.choices("walls")
SHIFTING_CHOICES = registry.choices("shifting")
SWITCH_CHOICES = ("auto", "on", "off")  # corrected-scheme ingredients: auto = its default


class ConfigError(ValueError):
    """A bad option value; the message names the option and the accepted range."""


@dataclass(frozen=True)
class Option:
    """One option: its default, type, accepted choices or range, and help text."""

    name: str
    default: object
    type: type
    help: str
    choices: tuple | None = None
    low: float | None = None  # inclusive unless low_open
    high: float | None = None
    low_open: bool = False

    def describe_range(self):
        if self.choices:
            return "one of " + ", ".join(map(str, self.choices))
        lo = "(" if self.low_open else "["
        # integers in full (a seed's range is [0, 2147483647], not 2.14748e+09)
        num = (lambda v: str(int(v))) if self.type is int else (lambda v: f"{v:g}")
        a = "-inf" if self.low is None else num(self.low)
        b = "inf" if self.high is None else num(self.high)
        return f"in {lo}{a}, {b}]"

    def check(self, value):
        flag = "--" + self.name.replace("_", "-")
        if value is None and self.default is None:
            return None
        try:
            if self.type is bool:
                if isinstance(value, str):
                    if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
                        raise ValueError
                    value = value.lower() in ("true", "1", "yes")
                elif not isinstance(value, bool):
                    raise ValueError
            elif self.type is int:
                if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                    raise ValueError
                value = int(value)
            elif self.type is float:
                if isinstance(value, bool):
                    raise ValueError
                value = float(value)
            else:
                value = str(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{flag}: expected {self.type.__name__}, got {value!r}") from None
        if self.choices and value not in self.choices:
            raise ConfigError(f"{flag}: {value!r} is not accepted; {self.describe_range()}")
        if self.type in (int, float):
            if not math.isfinite(value):
                raise ConfigError(f"{flag}: must be finite, got {value!r}")
            bad_low = self.low is not None and (value <= self.low if self.low_open else value < self.low)
            bad_high = self.high is not None and value > self.high
            if bad_low or bad_high:
                raise ConfigError(f"{flag}: {value!r} is out of range; must be {self.describe_range()}")
        return value


# Options shared by every case. Defaults are the README's; ranges are checked here and the
# combination rules (cfl vs integrator, hdx vs kernel, ...) in RunConfig.validate.
RUN_OPTIONS: tuple[Option, ...] = (
    Option("scheme", "5", str, "SPH scheme of docs/schemes.md, or 'corrected' (docs/corrected_scheme.md)",
           choices=registry.choices("scheme")),
    Option("viscosity", "mg", str, "viscous term", choices=VISCOSITY_CHOICES),
    Option("laplacian_order", 2, int, "order of --viscosity corrected: 2, or 4 (its leading smoothing error "
           "removed by a second pass, docs/corrected_scheme.md)", choices=(2, 4)),
    Option("alpha", 0.1, float, "artificial-viscosity coefficient (with --viscosity artificial)", low=0.0, high=10.0),
    Option("kernel", "wendland-c2", str, "smoothing kernel", choices=registry.choices("kernel")),
    Option("integrator", "rk4", str, "time integrator", choices=registry.choices("integrator")),
    Option("cfl", None, float, "acoustic CFL number, dt = cfl h / c0 (default 0.5 for rk4, 0.25 for symplectic)",
           low=0.0, high=2.0, low_open=True),
    Option("resolution", 50, int, "particles per unit length", low=4, high=4000),
    Option("hdx", 1.5, float, "smoothing length over particle spacing h/dx (at least the kernel's minimum: "
           + ", ".join(f"{k} {v.min_hdx:g}" for k, v in ((e.name, e.cls) for e in registry.kernels.values())) + ")",
           low=0.5, high=6.0),
    Option("t_end", None, float, "end time (default: the case's)", low=0.0, high=1e6, low_open=True),
    Option("n_outputs", 50, int, "number of output intervals", low=1, high=100000),
    Option("eos", "linear", str, "equation of state", choices=EOS_CHOICES),
    Option("background_pressure", 0.0, float, "background pressure added to the EOS (not with a free surface)",
           low=0.0, high=1e6),
    Option("diffusion", "none", str, "delta-SPH density diffusion (schemes 2 and 5)", choices=DIFFUSION_CHOICES),
    Option("delta", 0.1, float, "delta-SPH coefficient", low=0.0, high=1.0),
    Option("shifting", "none", str, "particle shifting (delta+-SPH, Sun et al. 2017)", choices=SHIFTING_CHOICES),
    Option("shift_iterations", 3, int, "iterations of --shifting ipst per step", low=1, high=100),
    Option("shift_every", 1, int, "--shifting ipst after every k-th step only (1: every step)", low=1, high=1000),
    Option("shift_taylor_order", 1, int, "order of the Taylor correction after --shifting ipst: 1, or 2 "
           "(with the corrected Hessian)", choices=(1, 2)),
    Option("shift_tolerance", 0.0, float, "--shifting ipst stops iterating when the largest displacement is "
           "below this fraction of dx (0: always --shift-iterations)", low=0.0, high=0.1),
    Option("shift_correction", "auto", str, "Taylor correction of velocity and density after a shift "
           "(auto: on for ipst, off for delta-plus)", choices=SWITCH_CHOICES),
    Option("kernel_correction", "auto", str, "first-order kernel-gradient correction L grad W of the "
           "corrected scheme (auto: on for it; not for schemes 1-5)", choices=SWITCH_CHOICES),
    Option("momentum_projection", "auto", str, "remove the mean pair force and shift velocity correction "
           "(auto: on for the corrected scheme without walls; not for schemes 1-5)", choices=SWITCH_CHOICES),
    Option("mass_init", "plain", str, "scheme 1 mass initialisation", choices=MASS_INIT_CHOICES),
    Option("walls", "free-slip", str, "boundary condition of the mirror-ghost walls (cases with walls)",
           choices=WALL_CHOICES),
    Option("perturbation", 0.0, float, "random lattice perturbation as a fraction of dx", low=0.0, high=0.5),
    Option("seed", 0, int, "seed of the lattice perturbation", low=0, high=2**31 - 1),
    Option("skin", None, float, "neighbour-list skin in units of h (default: the solver's, 0.5, less in a small "
           "periodic box; 0: rebuild at every evaluation)", low=0.0, high=2.0),
    Option("threads", None, int, "Numba threads (default: the thread policy, solver.threads: 1 below 1000 particles, else the free cores)", low=1, high=1024),
    Option("snapshots", 0, int, "particle snapshots (positions, velocity, pressure, density, free-surface flag) "
           "at this many equally spaced output times; also written as VTK (.vtu) next to --out", low=0, high=10000),
)
RUN_OPTION_BY_NAME = {o.name: o for o in RUN_OPTIONS}


@dataclass(frozen=True)
class RunConfig:
    """The resolved options of one run (solver options plus the case's parameters)."""

    case: str
    options: dict
    case_params: dict = field(default_factory=dict)

    @classmethod
    def build(cls, case, **values) -> "RunConfig":
        """Validate ``values`` (run options and case parameters, by name) against the
        options' ranges and the case's parameters; unknown names are an error."""
        case_opts = {o.name: o for o in case.parameters}
        unknown = set(values) - set(RUN_OPTION_BY_NAME) - set(case_opts)
        if unknown:
            known = sorted(set(RUN_OPTION_BY_NAME) | set(case_opts))
            raise ConfigError(f"unknown option(s) {', '.join(sorted(unknown))}; known: {', '.join(known)}")
        options = {}
        for o in RUN_OPTIONS:
            v = values.get(o.name)
            options[o.name] = o.default if v is None else o.check(v)
        if options["t_end"] is None:
            options["t_end"] = float(case.default_t_end)
        params = {}
        for o in case.parameters:
            v = values.get(o.name)
            params[o.name] = o.default if v is None else o.check(v)
        cfg = cls(case.name, options, params)
        cfg.validate(case)
        return cfg

    def __getattr__(self, name):
        try:
            return self.options[name] if name in self.options else self.case_params[name]
        except KeyError:
            raise AttributeError(name) from None

    def validate(self, case):
        o = self.options
        kernel = registry.kernels[o["kernel"]].cls
        if o["hdx"] < kernel.min_hdx:
            raise ConfigError(
                f"--hdx: {o['hdx']:g} is below the minimum {kernel.min_hdx:g} for kernel {o['kernel']} "
                f"(too few neighbours in the support)")
        integ = registry.integrators[o["integrator"]].cls
        if o["cfl"] is not None and o["cfl"] > integ.max_cfl:
            raise ConfigError(
                f"--cfl: {o['cfl']:g} is above the stability bound {integ.max_cfl:g} of the "
                f"{o['integrator']} integrator; must be in (0, {integ.max_cfl:g}]")
        scheme = registry.schemes[o["scheme"]].component
        viscosity = None if o["viscosity"] == "none" else registry.viscosities[o["viscosity"]]
        shifting = None if o["shifting"] == "none" else registry.shiftings[o["shifting"]]
        if o["diffusion"] != "none" and not scheme.supports_diffusion:
            raise ConfigError(
                f"--diffusion: {o['diffusion']} is defined for schemes 2 and 5 (continuity), "
                f"not for scheme {o['scheme']}")
        if not scheme.corrected:
            for name in ("kernel_correction", "momentum_projection"):
                if o[name] == "on":
                    raise ConfigError(f"--{name.replace('_', '-')}: on applies to the corrected scheme only, "
                                      f"not scheme {o['scheme']}")
        # an option applies to the components whose registry entry takes it
        if o["laplacian_order"] != 2 and not _takes(viscosity, "laplacian_order"):
            raise ConfigError(f"--laplacian-order: 4 applies to --viscosity {_takers('viscosity', 'laplacian_order')} only")
        if o["shift_tolerance"] > 0 and not _takes(shifting, "shift_tolerance"):
            raise ConfigError(f"--shift-tolerance: applies to --shifting {_takers('shifting', 'shift_tolerance')} only")
        if o["shift_taylor_order"] != 1 and not _takes(shifting, "shift_taylor_order"):
            raise ConfigError(f"--shift-taylor-order: applies to --shifting {_takers('shifting', 'shift_taylor_order')} only")
        if o["shift_every"] != 1 and not _takes(shifting, "shift_every"):
            raise ConfigError(f"--shift-every: applies to --shifting {_takers('shifting', 'shift_every')} only")
        if o["shift_correction"] == "on" and shifting is None:
            raise ConfigError(f"--shift-correction: on needs --shifting {' or '.join(registry.shiftings)}")
        if o["mass_init"] == "volume-matrix" and o["scheme"] != "1":
            raise ConfigError("--mass-init: volume-matrix applies to scheme 1 only")
        lagged = o["diffusion"] != "none" and getattr(registry.diffusions[o["diffusion"]].cls, "lagged", False)
        if lagged and (scheme.corrected or (viscosity is not None and "correction_terms" in viscosity.prepasses)):
            unlagged = [e.name for e in registry.diffusions.values() if e.prepasses]
            raise ConfigError(f"--diffusion: {o['diffusion']} is built into the lecture schemes' force loop, not with "
                              f"the corrected scheme or --viscosity {o['viscosity']}; use {' or '.join(unlagged)}")
        if o["background_pressure"] > 0 and case.has_free_surface:
            raise ConfigError(
                f"--background-pressure: must be 0 for case {case.name}, which has a free surface "
                f"(a background pressure there is a spurious surface force)")
        case.validate(self)

    def resolved(self) -> dict:
        """Every option with its final value (the dataset's provenance)."""
        integ = registry.integrators[self.options["integrator"]].cls
        d = dict(self.options)
        if d["cfl"] is None:
            d["cfl"] = integ.default_cfl
        return {"case": self.case, **d, "case_params": dict(self.case_params)}

    def replace(self, case, **changes) -> "RunConfig":
        merged = {**self.options, **self.case_params, **changes}
        return RunConfig.build(case, **merged)


def _takes(entry, option: str) -> bool:
    """Whether a chosen component (registry entry or None) takes run option ``option``."""
    return entry is not None and option in entry.options.values()


def _takers(kind: str, option: str) -> str:
    """The names of the components of ``kind`` that take ``option`` (for error messages)."""
    return " or ".join(e.name for e in registry.KINDS[kind].values() if option in e.options.values())


# --------------------------------------------------------------------------------------------
# Case parameters: checked when a case is loaded, before its options reach argparse


def validate_case_parameters(case, source: str | None = None) -> None:
    """A case's declared parameters must be ``Option``s with distinct identifier names that
    do not shadow a run option (``--resolution`` would mean two things), and each default must
    lie in its own range. ConfigError naming the case file and the parameter."""
    where = f"case {source or getattr(case, 'name', '?')}"
    params = getattr(case, "parameters", ())
    if not isinstance(params, (tuple, list)):
        raise ConfigError(f"{where}: parameters must be a tuple of sphverify.config.Option, got {params!r}")
    seen = set()
    for o in params:
        if not isinstance(o, Option):
            raise ConfigError(f"{where}: parameters: {o!r} is not a sphverify.config.Option")
        if not isinstance(o.name, str) or not o.name.isidentifier():
            raise ConfigError(f"{where}: parameter name {o.name!r} must be a Python identifier")
        if o.name in RUN_OPTION_BY_NAME or o.name in RESERVED_CLI_NAMES:
            raise ConfigError(f"{where}: parameter {o.name!r} has the name of a run option "
                              f"(--{o.name.replace('_', '-')}); rename it")
        if o.name in seen:
            raise ConfigError(f"{where}: parameter {o.name!r} is declared twice")
        seen.add(o.name)
        if o.type not in (int, float, str, bool):
            raise ConfigError(f"{where}: parameter {o.name!r}: type must be int, float, str or bool, got {o.type!r}")
        if o.default is None:
            raise ConfigError(f"{where}: parameter {o.name!r} needs a default")
        try:
            o.check(o.default)
        except ConfigError as e:
            raise ConfigError(f"{where}: parameter {o.name!r}: its own default {o.default!r} is not accepted "
                              f"({e}); fix the case's Option") from None


# names the run command line uses besides RUN_OPTIONS (a case parameter may not take them)
RESERVED_CLI_NAMES = ("case", "out", "quiet", "help", "h", "checkpoint", "resume", "overwrite", "allow_large")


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
    import os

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
        import os

        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


_PROBES: dict = {}
# the last probe's Setup when the probe was the run's own configuration (resolution <= the probe
# resolution, no perturbation): taken once by runner.build_simulation instead of a second setup
_PROBE_SETUP: dict = {}


def _setup_key(case, config) -> tuple:
    import json

    return (id(case), json.dumps(config.options, sort_keys=True, default=str),
            json.dumps(config.case_params, sort_keys=True, default=str))


def take_probe_setup(case, config):
    """The cost probe's Setup of exactly ``config`` (once), else None."""
    return _PROBE_SETUP.pop(_setup_key(case, config), None)


def _probe(case, config: "RunConfig"):
    """Particles per resolution^2, h*resolution, c0, nu and body-force magnitude of the case,
    from its setup at a small resolution (a few ms; cached per configuration without resolution)."""
    import json

    opts = {k: v for k, v in config.options.items()
            if k not in ("resolution", "t_end", "n_outputs", "cfl", "integrator", "threads", "snapshots", "seed")}
    key = (case.name, id(case), json.dumps(opts, sort_keys=True, default=str),
           json.dumps(config.case_params, sort_keys=True, default=str))
    if key not in _PROBES:
        res = min(int(config.resolution), PROBE_RESOLUTION)
        probe = RunConfig(case.name, {**config.options, "resolution": res, "perturbation": 0.0},
                          dict(config.case_params))
        from sphverify.cases.base import checked_setup

        setup = checked_setup(case, probe)
        import numpy as np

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
