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
