"""What a verification case owns: its particle layout, forces, boundaries, exact solution,
metrics and the behaviour theory expects.

A case is a subclass of ``Case``. ``setup(config)`` returns a ``Setup`` (the particles and the
solver components the case needs); ``metrics(sim, t, config)`` returns the per-output-time metrics
against the exact solution; ``summary(times, series, config)`` returns scalar metrics computed from the whole
time series (fitted rates, periods). A user case lives in a Python file that defines a
module-level ``CASE`` (an instance of a ``Case`` subclass), see README.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from solver import registry
from sphverify.config import ConfigError, Option


@dataclass
class Setup:
    """What the solver needs from a case: particles, domain, smoothing length and physics.
    ``viscosity_mu`` is the physical dynamic viscosity (the CLI's ``--viscosity`` chooses the
    term that carries it). ``c0`` is the speed of sound."""

    particles: object
    box: object
    h: float
    dx: float
    c0: float
    rho0: float = 1.0
    viscosity_mu: float = 0.0
    body_force: object = None
    free_surface: bool = False
    walls: tuple = ()  # solver.walls.Wall instances; the run option --walls sets their condition
    attrs: dict = field(default_factory=dict)


class Case:
    """Base class of verification cases. Subclasses set the class attributes and implement
    ``setup`` and ``exact``/``metrics``."""

    name: str = ""
    description: str = ""
    has_free_surface: bool = False
    default_t_end: float = 1.0
    parameters: tuple[Option, ...] = ()
    # what theory predicts, for reports and convergence tests (e.g. {"velocity_error_l1": 2})
    expected_order: dict = {}
    # metric name -> "error" (exact value 0), "ratio" (exact value 1) or "quantity" (exact value
    # unknown): the exact values the metric self-tests check, and where Richardson applies
    metric_kinds: dict = {}
    # what theory or the lecture says the metrics tend to (sphverify.claims.Expectation): the
    # verdict table checks each on the finest run of every matching line of every study
    expectations: tuple = ()

    # CF-style metadata: the unit of each kind of quantity in this case's non-dimensional
    # variables (e.g. {"time": "L/U", "energy": "rho0 U^2 L^2 per unit depth"}), and per metric
    # (long name, unit kind or a literal unit; "1" for dimensionless, with the scale it is
    # relative to in the long name). ``variable_attrs`` resolves them.
    units: dict = {}
    metric_attrs: dict = {}

    def variable_attrs(self, name: str) -> dict:
        """``long_name`` and ``units`` of a variable of this case's datasets (run diagnostics,
        case metrics and summaries, ``final_<series>``); ``units`` is "unknown" only for a
        variable nobody declared."""
        key = name[len("final_"):] if name.startswith("final_") and name not in self.metric_attrs else name
        if key in DIAGNOSTIC_VARIABLES:
            long_name, kind = DIAGNOSTIC_VARIABLES[key]
        elif key in self.metric_attrs:
            long_name, kind = self.metric_attrs[key]
        elif self.metric_kinds.get(key) in ("error", "ratio"):
            long_name, kind = key.replace("_", " "), "1"
        else:
            long_name, kind = key.replace("_", " "), "unknown"
        if name != key:
            long_name = f"{long_name}, at t_end"
        return {"long_name": long_name, "units": self.units.get(kind, kind)}

    # the report's knowledge of the case: which metrics its convergence panels and run table
    # show (default: the [convergence] metric and every error metric), and its time-series figure
    report_metrics: tuple = ()
    report_scalars: tuple = ()

    def report_figure(self, study, runs):
        """A figure of the case's time series for the report (None: the generic one)."""
        return None

    def validate(self, config):
        """Case-specific checks of a configuration (raise ``ConfigError`` naming the option)."""

    def reference_cost(self, config):
        """``(steps, what)`` of a reference solution the metrics march beside the run (checked
        against the cost limits by ``sphverify.cost.check_cost``), or None."""
        return None

    def setup(self, config) -> Setup:
        raise NotImplementedError

    def metrics(self, sim, t: float, config) -> dict:
        """Per-output-time metrics (floats) of the current simulation state."""
        return {}

    def summary(self, times: np.ndarray, series: dict, config) -> dict:
        """Scalar metrics from the recorded time series."""
        return {}


# --------------------------------------------------------------------------------------------
# What a case's own code returns, checked where it is produced (a user case can return anything)


class CaseResultError(ValueError):
    """A case's ``setup``, ``metrics`` or ``summary`` returned something of the wrong kind;
    ``file`` and ``line`` locate the method (the case file for a user case)."""

    def __init__(self, case, method: str, message: str):
        super().__init__(message)
        self.method = method
        self.file, self.line = _method_location(case, method)

    def located(self) -> str:
        return f"{self.file}, line {self.line}: {self}"


def _method_location(case, method):
    import inspect

    fn = getattr(type(case), method, None)
    try:
        return inspect.getsourcefile(fn) or "?", inspect.getsourcelines(fn)[1]
    except (TypeError, OSError):
        return getattr(case, "source_file", "?"), 0


def _real_number(case, method: str, name, value) -> float:
    what = f"{method} value {name!r}"
    if isinstance(value, (str, bytes)):
        raise CaseResultError(case, method, f"{what} is a {type(value).__name__} ({str(value)[:30]!r}), "
                                            "expected a real number")
    try:
        a = np.asarray(value)
    except Exception:  # an object numpy cannot take
        a = np.asarray(object())
    if a.ndim != 0:
        raise CaseResultError(case, method, f"{what} is an array of shape {a.shape}, expected one real number "
                                            f"per {'output' if method == 'metrics' else 'run'}")
    if a.dtype.kind not in "biuf":
        raise CaseResultError(case, method, f"{what} is a {type(value).__name__} ({str(value)[:30]}), expected a "
                                            "real number")
    return float(a)


def checked_values(case, method: str, values, names=None) -> dict:
    """``values`` returned by the case's ``method`` ("metrics" or "summary"): a dict of
    identifier -> real number, with the same names at every output when ``names`` is given
    (the first output's); CaseResultError naming the method, the value and what is wrong."""
    from collections.abc import Mapping

    if not isinstance(values, Mapping):
        raise CaseResultError(case, method, f"{method} returned a {type(values).__name__}, expected a dict of "
                                            "name -> number")
    out = {}
    for k, v in values.items():
        if not isinstance(k, str) or not k.isidentifier():
            raise CaseResultError(case, method, f"{method} name {k!r} must be a string usable as a variable name")
        out[k] = _real_number(case, method, k, v)
    if names is not None and list(out) != list(names) and set(out) != set(names):
        gone, new = sorted(set(names) - set(out)), sorted(set(out) - set(names))
        raise CaseResultError(case, method, f"{method} names changed between outputs (missing now: "
                                            f"{', '.join(gone) or '-'}; new: {', '.join(new) or '-'}); every output "
                                            "must return the same names")
    return out


def checked_setup(case, config) -> "Setup":
    """``case.setup(config)``, refused in one line (ConfigError with the file and line of the
    case's ``setup``) when it does not return a Setup."""
    s = case.setup(config)
    if not isinstance(s, Setup):
        e = CaseResultError(case, "setup", f"setup returned {type(s).__name__}, expected a "
                                           "sphverify.cases.base.Setup(particles=..., box=..., h=..., dx=..., c0=...)")
        raise ConfigError(e.located())
    return s


# the run diagnostics every case records (``Simulation.diagnostics``): long name, unit kind
DIAGNOSTIC_VARIABLES = {
    "kinetic_energy": ("kinetic energy E_k = sum m |u|^2 / 2", "energy"),
    "internal_energy": ("internal (compressive) energy E_c = sum m e(rho)", "energy"),
    "potential_energy": ("potential energy E_p of the body force", "energy"),
    "viscous_dissipated_energy": ("energy dissipated by the viscous term, time integral of P_v", "energy"),
    "diffusion_dissipated_energy": ("energy dissipated by density diffusion, time integral of P_d", "energy"),
    "energy_balance_residual": ("E_k + E_p + E_c + E_v + E_d minus its initial value", "energy"),
    "viscous_power": ("viscous power P_v = -sum m u . viscous acceleration", "power"),
    "diffusion_power": ("density-diffusion power P_d = -sum m p / rho^2 D", "power"),
    "linear_momentum_x": ("linear momentum sum m u", "momentum"),
    "linear_momentum_y": ("linear momentum sum m v", "momentum"),
    "angular_momentum": ("angular momentum sum m (x v - y u)", "angular_momentum"),
    "max_speed": ("largest particle speed max |u|", "speed"),
    "min_density": ("smallest particle density", "density"),
    "max_density": ("largest particle density", "density"),
    "energy_residual_max": ("max over time of |energy balance residual|", "energy"),
    "wall_time_s": ("wall-clock time of the whole run (compilation or cache load included)", "s"),
    "run_time_s": ("wall-clock time of the time loop without the case's metrics and reference (= solver_time_s)", "s"),
    "n_particles": ("number of fluid particles", "1"),
    "n_steps": ("number of time steps", "1"),
    "t_end": ("end time of the run", "time"),
}


def scales(length: str, time: str, density: str, rate: str | None = None, per_depth: bool = True) -> dict:
    """The unit of every kind of quantity from a case's length, time and density scales
    (``rate``: how 1/time reads, e.g. "Omega" for time "1/Omega"). In 2D, extensive quantities
    are per unit depth."""
    depth = " per unit depth" if per_depth else ""
    f = rate or f"1/({time})"
    fr = f if rate and rate.isidentifier() else f"({f})"
    from sphverify.units import simplify_units

    raw = {"time": time, "length": length, "speed": f"{length} {fr}", "density": density,
           "pressure": f"{density} {length}^2 {fr}^2", "energy": f"{density} {length}^4 {fr}^2{depth}",
           "power": f"{density} {length}^4 {fr}^3{depth}", "momentum": f"{density} {length}^3 {fr}{depth}",
           "angular_momentum": f"{density} {length}^4 {fr}{depth}", "rate": f}
    return {k: simplify_units(v) for k, v in raw.items()}  # "L (U/L)" reads "U"


def initial_density(p, config, c0: float, rho0: float = 1.0) -> np.ndarray:
    """Density of pressure ``p`` (without background pressure) by the inverse of the run's EOS
    (``--eos``), so that the initial state is the one the solver's EOS maps back to ``p``."""
    from solver.eos import EOS_REGISTRY

    return np.asarray(EOS_REGISTRY[config.eos](c0=c0, rho0=rho0).density(p), dtype=float)


def lattice(nx: int, ny: int, dx: float, origin=(0.0, 0.0)) -> np.ndarray:
    """Cell-centred Cartesian lattice of ``nx * ny`` points, spacing ``dx``."""
    gx = origin[0] + (np.arange(nx) + 0.5) * dx
    gy = origin[1] + (np.arange(ny) + 0.5) * dx
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel()])


def perturb(pos: np.ndarray, dx: float, fraction: float, seed: int) -> np.ndarray:
    """Uniform random displacement of each coordinate in ``[-fraction dx, fraction dx]``."""
    if fraction <= 0:
        return pos
    rng = np.random.default_rng(seed)
    return pos + rng.uniform(-fraction * dx, fraction * dx, size=pos.shape)


def fit_exponential_rate(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of ``log y`` against ``t`` (the rate of ``y ~ e^{rate t}``)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(t[ok], np.log(y[ok]), 1)[0])


def endpoint_exponential_rate(t: np.ndarray, y: np.ndarray) -> float:
    """``log(y_last / y_first) / (t_last - t_first)``: the rate of ``y ~ e^{rate t}`` from the
    first and the last sample, exact for an exponential and independent of the samples in
    between (so of the number of outputs). NaN if either end is non-finite or <= 0."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.size < 2 or not (np.isfinite(y[[0, -1]]).all() and y[0] > 0 and y[-1] > 0) or not t[-1] > t[0]:
        return math.nan
    return float(math.log(y[-1] / y[0]) / (t[-1] - t[0]))


def check_resolution_fits(config, length: float, name: str = "domain"):
    """The periodic length must hold more than two kernel supports (minimum-image search)."""
    kernel = registry.kernels[config.kernel].cls
    dx = 1.0 / config.resolution
    reach = (kernel.support + (config.skin or 0.0)) * config.hdx * dx
    if length <= 2.0 * reach:
        n_min = math.floor(2.0 * (kernel.support + (config.skin or 0.0)) * config.hdx / length) + 1
        raise ConfigError(
            f"--resolution: {config.resolution} is too small for the {name} of length {length:g} at "
            f"hdx {config.hdx:g} (kernel support plus skin must be below half of it); use >= {n_min}")
