"""Oscillating drop under a central force (docs/cases.md).

Circular drop of radius R, body force ``-Omega^2 r``, initial ``u = A0 (x, -y)`` and
``p = rho0 (A0^2 + Omega^2)(R^2 - r^2)/2``.

References (``sphverify.references.oscillating_drop``):

* inviscid runs (``--viscosity none`` or ``artificial``): the drop stays an ellipse with
  semi-axes ``a`` and ``b = R^2/a``, ``u = A(t)(x, -y)``, from the exact ellipse ODE:
  ``semi_axis_a_exact``, ``semi_axis_error`` (and its RMS over the run, ``semi_axis_error_rms``),
  ``period_exact``, ``period_error`` and ``period_error_signed`` (the period from crossings of
  the run's own a(0), ``upward_crossing_period``); their claims (a floor at fixed h/dx,
  convergence along h ~ dx^(1-eps)) are in sphverify.claims and docs/claims.md;
* viscous runs (``mg``, ``morris``): the viscous affine model (same ellipse kinematics, the
  dissipation ``4 mu A^2 pi a b`` through a Rayleigh function), exact for the dissipation at
  leading order in 1/Re only (the surface boundary layer is neglected): ``semi_axis_a_model``,
  ``semi_axis_model_error``, ``period_model``, ``period_model_error``, and the oscillation
  energy's decay against the model (``energy_decay_ratio``) and against the small-amplitude
  rate ``8 nu / R^2`` (``energy_decay_ratio_linear``, exact only as A0 -> 0). No convergence
  order: a leading-order model leaves an O(Re^-1/2) floor. The viscous power ratio
  ``P_v / (4 mu A^2 pi a b)`` uses the run's own fitted A, a, b (the lecture: MG -> 1, Morris
  -> 1/2 for this flow).

The oscillation energy of a run is that of its fitted ellipse motion,
``oscillation_energy(a, b, A)`` (E_k + E_p above the drop at rest); it decays as
``e^{-rate t} P(t)`` with P of period T/2 (half the semi-axis period), so its rate is the
one-period running-mean fit of ``sphverify.cases.standing_wave.energy_decay_rate``, measured
when the run covers at least two energy periods.
"""
from __future__ import annotations

import math

import numpy as np

from solver import Box, CentralForce, Particles, registry
from sphverify.cases.base import scales, Case, initial_density, Setup, lattice, perturb
from sphverify.config import ConfigError, Option
from sphverify.claims import Expectation
from sphverify.references import oscillating_drop as ode

#: Energy fits need at least this many energy periods (T/2) in the run.
MIN_ENERGY_PERIODS = 2


def drop_particles(resolution: int, radius: float, layout: str):
    """Particles of the disc: a lattice clipped to ``r < R``, or concentric rings of spacing
    dx with ``round(2 pi r / dx)`` particles each (equal areas ``dx^2`` per particle)."""
    dx = 1.0 / resolution
    if layout == "lattice":
        n = int(math.ceil(2 * radius / dx)) + 2
        pos = lattice(n, n, dx, origin=(-n * dx / 2, -n * dx / 2))
        pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < radius]
        vol = np.full(len(pos), dx * dx)
        return pos, vol, dx
    rings = [np.zeros((1, 2))]
    vols = [np.array([math.pi * (dx / 2) ** 2])]
    k = 1
    while (k + 0.5) * dx <= radius + 1e-12:
        r = k * dx
        m = max(1, int(round(2 * math.pi * r / dx)))
        th = (np.arange(m) + 0.5 * (k % 2)) * 2 * math.pi / m
        rings.append(np.column_stack([r * np.cos(th), r * np.sin(th)]))
        # annulus [r - dx/2, r + dx/2] shared by the ring's particles
        vols.append(np.full(m, 2 * math.pi * r * dx / m))
        k += 1
    return np.concatenate(rings), np.concatenate(vols), dx


class OscillatingDrop(Case):
    name = "oscillating-drop"
    description = "2D drop under central force -Omega^2 r (free surface, ellipse ODE reference)"
    has_free_surface = True
    default_t_end = 10.0
    parameters = (
        Option("a0", 1.0, float, "initial strain rate A0", low=0.0, high=5.0, low_open=True),
        Option("omega", 1.0, float, "central-force frequency Omega", low=0.0, high=10.0, low_open=True),
        Option("re", 100.0, float, "Reynolds number Omega R^2 / nu (with --viscosity mg|morris)", low=1.0, high=1e7),
        Option("mach", 0.1, float, "Mach number R sqrt(A0^2 + Omega^2) / c0", low=0.0, high=0.3, low_open=True),
        Option("layout", "lattice", str, "particle layout", choices=("lattice", "rings")),
    )
    # inviscid runs only (viscous runs have no semi_axis_error: their model is leading-order)
    expected_order = {"semi_axis_error": 1.0}
    metric_kinds = {"semi_axis_error": "error", "semi_axis_error_max": "error", "period_error": "error",
                    "semi_axis_error_rms": "error",
                    "semi_axis_model_error": "error", "semi_axis_model_error_max": "error",
                    "period_model_error": "error", "energy_decay_ratio": "ratio", "viscous_power_ratio": "ratio"}
    # claims of sphverify.claims: convergence of each metric's distance from its exact value
    # along the study's paths (a band at one resolution is a regression guard)
    expectations = (
        Expectation("drop.mg-power", "viscous_power_ratio", where=(("viscosity", "mg"),)),
        Expectation("drop.morris-power", "viscous_power_ratio", where=(("viscosity", "morris"),)),
        Expectation("drop.energy-decay", "energy_decay_ratio", where=(("viscosity", "mg"),), min_t_end=5.0),
        # the whole-run semi-axis error along the growing-h/dx path (the fixed-h/dx paths stall:
        # the period claims of studies/oscillating_drop.toml)
        Expectation("drop.semi-axis", "semi_axis_error_rms", where=(("viscosity", "none"),),
                    only_paths=("h ~ dx^0.75",)),
    )
    units = scales(length="R", time="1/Omega", density="rho0", rate="Omega")
    metric_attrs = {
        "semi_axis_a": ("semi-axis a from the particles' second moments", "length"),
        "semi_axis_b": ("semi-axis b from the particles' second moments", "length"),
        "strain_rate_fit": ("least-squares A of u = A (x, -y)", "rate"),
        "viscous_power_theory": ("4 mu A^2 pi a b with the fitted A", "power"),
        "oscillation_energy": ("oscillation energy of the drop", "energy"),
        "oscillation_energy_model": ("oscillation energy of the viscous ellipse model", "energy"),
        "semi_axis_a_exact": ("inviscid ellipse ODE: semi-axis a", "length"),
        "semi_axis_a_model": ("viscous ellipse model: semi-axis a", "length"),
        "semi_axis_error": ("|a - a_exact| relative to R", "1"),
        "semi_axis_error_max": ("max over the run of |a - a_exact|, relative to R", "1"),
        "semi_axis_model_error": ("|a - a_model| relative to R", "1"),
        "semi_axis_model_error_max": ("max over the run of |a - a_model|, relative to R", "1"),
        "viscous_power_ratio": ("time integral of P_v / time integral of 4 mu A^2 pi a b", "1"),
        "semi_axis_error_rms": ("RMS over the run of |a - a_exact|, relative to R", "1"),
        "period": ("mean period from the upward crossings of the run's own a(0)", "time"),
        "period_error_signed": ("period / ODE period - 1", "1"),
        "period_exact": ("inviscid ellipse ODE period", "time"),
        "period_error": ("|period / ODE period - 1|", "1"),
        "period_model": ("viscous ellipse model period", "time"),
        "period_model_error": ("|period / model period - 1|", "1"),
        "energy_decay_rate": ("fitted decay rate of the oscillation energy", "rate"),
        "energy_decay_rate_model": ("the viscous model's energy decay rate", "rate"),
        "energy_decay_rate_linear": ("small-amplitude energy decay rate 8 nu / R^2", "rate"),
        "energy_decay_ratio": ("fitted energy decay rate / the viscous model's", "1"),
        "energy_decay_ratio_linear": ("fitted energy decay rate / the small-amplitude rate", "1"),
    }
    radius = 1.0
    rho0 = 1.0

    # work-precision: half an oscillation period, error max over time; a viscous drop is measured
    # against the viscous ellipse model (no exact solution)
    workprecision_metric = ("semi_axis_error_max", "scalar")
    workprecision_metric_fallback = "semi_axis_model_error_max"
    workprecision_options = dict(t_end=2.5, n_outputs=10)
    # stability probe: t_end 2.5 ~ half an oscillation period (4.83) = 35 acoustic radius crossings
    stability_probe = dict(options=dict(resolution=10, hdx=1.5, t_end=2.5, n_outputs=10),
                           energy_scale="kinetic", metric="semi_axis_error_max", metric_bound=0.2,
                           note="E_scale = E_k(0); metric semi_axis_error_max < 0.2 R")
    # the report: convergence panels (|ratio - 1| metrics are the report's derived errors) and run table
    report_metrics = ("semi_axis_error", "semi_axis_error_max", "period_error")
    report_scalars = ("final_semi_axis_error", "semi_axis_error_max", "period_error", "viscous_power_ratio",
                      "semi_axis_model_error_max", "energy_decay_ratio")

    def report_figure(self, study, runs):
        return drop_figure(study, runs)

    def validate(self, config):
        if config.resolution * self.radius < 8:
            raise ConfigError(f"--resolution: {config.resolution} gives fewer than 8 particles per radius; use >= 8")

    @staticmethod
    def is_viscous(config) -> bool:
        """The viscous model is the reference with a material viscous term (registry trait)."""
        return registry.is_physical_viscosity(config.viscosity)

    def nu(self, config) -> float:
        return config.omega * self.radius**2 / config.re

    def setup(self, config):
        R, A0, Om = self.radius, config.a0, config.omega
        pos, vol, dx = drop_particles(config.resolution, R, config.layout)
        pos = perturb(pos, dx, config.perturbation, config.seed)
        vel = A0 * np.column_stack([pos[:, 0], -pos[:, 1]])
        r2 = np.einsum("ij,ij->i", pos, pos)
        p = self.rho0 * (A0**2 + Om**2) * np.clip(R**2 - r2, 0, None) / 2
        c0 = R * math.sqrt(A0**2 + Om**2) / config.mach
        rho = initial_density(p, config, c0, self.rho0)
        mu = self.rho0 * self.nu(config)
        self._prepare_reference(config)
        return Setup(particles=Particles(pos=pos, vel=vel, rho=rho, volume=vol),
                     box=Box((-3 * R, -3 * R), (3 * R, 3 * R), (False, False)), h=config.hdx * dx, dx=dx,
                     c0=c0, rho0=self.rho0, viscosity_mu=mu, body_force=CentralForce(omega=Om), free_surface=True)

    def _reference_key(self, config):
        return (config.a0, config.omega, config.re, config.t_end, self.is_viscous(config))

    def _prepare_reference(self, config):
        nu = self.nu(config) if self.is_viscous(config) else 0.0
        self._reference = ode.trajectory(config.t_end, a0_rate=config.a0, omega=config.omega, radius=self.radius,
                                         nu=nu)
        self._key = self._reference_key(config)

    def reference(self, t, config):
        """``(a, A)`` of the run's reference (inviscid ODE or viscous model) at times ``t``."""
        if getattr(self, "_key", None) != self._reference_key(config):
            self._prepare_reference(config)
        return self._reference(t)

    def exact_semi_axis(self, t, config=None):
        """Semi-axis a of the reference at t (the one ``setup`` prepared when config is None)."""
        a, _ = self._reference(t) if config is None else self.reference(t, config)
        return float(a)

    def metrics(self, sim, t, config):
        y, m = sim.state, sim.mass
        c = (m[:, None] * y.pos).sum(0) / m.sum()
        x = y.pos - c
        # a uniform ellipse has <x^2> = a^2 / 4
        a = 2.0 * math.sqrt(float(np.sum(m * x[:, 0] ** 2) / m.sum()))
        b = 2.0 * math.sqrt(float(np.sum(m * x[:, 1] ** 2) / m.sum()))
        # least-squares A of u = A (x, -y)
        A = float(np.sum(m * (y.vel[:, 0] * x[:, 0] - y.vel[:, 1] * x[:, 1])) / np.sum(m * (x**2).sum(1)))
        mu = sim.mu
        a_ref, A_ref = (float(v) for v in self.reference(t, config))
        b_ref = self.radius**2 / a_ref
        out = {
            "semi_axis_a": a,
            "semi_axis_b": b,
            "strain_rate_fit": A,
            "viscous_power_theory": 4.0 * mu * A * A * math.pi * a * b,
            "oscillation_energy": float(ode.oscillation_energy(a, b, A, config.omega, self.rho0)),
        }
        if self.is_viscous(config):
            out.update(semi_axis_a_model=a_ref, semi_axis_model_error=abs(a - a_ref) / self.radius,
                       oscillation_energy_model=float(ode.oscillation_energy(a_ref, b_ref, A_ref, config.omega,
                                                                             self.rho0)))
        else:
            out.update(semi_axis_a_exact=a_ref, semi_axis_error=abs(a - a_ref) / self.radius)
        return out

    def summary(self, times, series, config):
        times = np.asarray(times, dtype=float)
        a = np.asarray(series["semi_axis_a"], dtype=float)
        viscous = self.is_viscous(config)
        out = {}
        # crossings of the run's own a(0) (the model's a(0) = R: the same estimator on both)
        period = upward_crossing_period(times, a)
        if math.isfinite(period):  # the run covers a period
            out["period"] = period
            if viscous:
                # a damped motion has no single period: the model's series through the same estimator
                ref_period = upward_crossing_period(times, np.asarray(series["semi_axis_a_model"], dtype=float))
                out.update(period_model=ref_period, period_model_error=abs(period - ref_period) / ref_period)
            else:
                ref_period = ode.period(config.a0, config.omega, self.radius)
                out.update(period_exact=ref_period, period_error=abs(period - ref_period) / ref_period,
                           period_error_signed=period / ref_period - 1.0)
        if not viscous:
            out["semi_axis_error_max"] = float(np.max(series["semi_axis_error"]))
            out["semi_axis_error_rms"] = time_rms(times, series["semi_axis_error"])
            return out
        out["semi_axis_model_error_max"] = float(np.max(series["semi_axis_model_error"]))
        pv, pt = np.asarray(series["viscous_power"], dtype=float), np.asarray(series["viscous_power_theory"], dtype=float)
        if np.max(pt) > 0:
            # time-averaged ratio: ratio of the time integrals (robust where A(t) passes zero)
            out["viscous_power_ratio"] = float(np.trapezoid(pv, times) / np.trapezoid(pt, times))
        nu = self.nu(config)
        out["energy_decay_rate_linear"] = ode.linear_energy_decay_rate(nu, self.radius)
        energy_period = 0.5 * ode.model_period(config.a0, config.omega, self.radius, nu)
        if times[-1] >= MIN_ENERGY_PERIODS * energy_period:
            from sphverify.cases.standing_wave import energy_decay_rate

            # energy_decay_rate returns half the energy's rate (an amplitude rate)
            rate = 2.0 * energy_decay_rate(times, series["oscillation_energy"], energy_period)
            rate_model = 2.0 * energy_decay_rate(times, series["oscillation_energy_model"], energy_period)
            out.update(energy_decay_rate=rate, energy_decay_rate_model=rate_model, energy_decay_ratio=rate / rate_model,
                       energy_decay_ratio_linear=rate / out["energy_decay_rate_linear"])
        return out


def upward_crossing_period(t, a, level=None):
    """Mean period from the upward crossings of ``a = level`` after t = 0, located on a cubic
    spline of the sampled series (error O(dt^4): ~1e-7 of the period at 10 outputs per time
    unit, tests/test_drop_period.py). ``level`` defaults to the run's own first sample a(0):
    t = 0 is then an upward crossing (da/dt = A0 a > 0) and the K-th later one is at exactly K
    periods for any periodic motion, whatever the discretised drop's a(0) (a clipped lattice
    starts with a(0) != R; crossings of a = R would then be shifted by a phase, not timed a
    period apart). With K crossings found the estimate is t_K / K (NaN without one). The
    ellipse ODE's period does not depend on R (only on A0 / Omega: the reference's module
    docstring), so a drop whose area differs from pi R^2 keeps the reference period."""
    from scipy.interpolate import CubicSpline
    from scipy.optimize import brentq

    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    if len(t) < 4:
        return math.nan
    level = float(a[0]) if level is None else float(level)
    s = a - level
    spline = CubicSpline(t, s)
    last, count = math.nan, 0
    for k in range(1, len(s) - 1):
        if s[k] <= 0 < s[k + 1]:
            last = t[k] if s[k] == 0 else float(brentq(spline, t[k], t[k + 1], xtol=1e-14))
            count += 1
    return last / count if count else math.nan


def time_rms(t, e) -> float:
    """``sqrt((1/T) int_0^T e^2 dt)`` by the trapezoidal rule: a norm of an error over the whole
    run (not one instant, where a phase error can pass through zero)."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    if len(t) < 2 or t[-1] <= t[0]:
        return math.nan
    return float(math.sqrt(np.trapezoid(e * e, t) / (t[-1] - t[0])))


# --------------------------------------------------------------------------------------------
# Report


def drop_figure(study, runs):
    """The report's figure of this case's time series (every ok or unstable run of a study)."""
    from sphverify.report.figures import legend as _legend, legend_label as _legend_label, run_styles as _run_styles, time_label as _time_label, new_figure

    any_power = any("viscous_power" in ds and np.nanmax(np.abs(ds["viscous_power"].values)) > 0 for _, ds in runs)
    fig = new_figure(f"{study.name}: oscillating drop", "semi-axis against the ellipse ODE; "
                     + ("viscous power against 4 mu A^2 pi a b" if any_power else "semi-axis error"))
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    exact_drawn = False
    for (run, ds), color in zip(runs, _run_styles(study, runs)):
        t = ds["time"].values
        label = _legend_label(study, run)
        if "semi_axis_a" in ds:
            ax1.plot(t, ds["semi_axis_a"].values, color=color, label=label)
        if "semi_axis_a_exact" in ds and not exact_drawn:
            ax1.plot(t, ds["semi_axis_a_exact"].values, "k--", lw=1.2, label="exact (ellipse ODE)", zorder=5)
            exact_drawn = True
        if "semi_axis_a_model" in ds:  # viscous runs: the viscous ellipse model, per run's Re
            ax1.plot(t, ds["semi_axis_a_model"].values, "--", color=color, lw=1.0,
                     label="viscous ellipse model" if not exact_drawn else None)
            exact_drawn = True
        if any_power and "viscous_power" in ds:
            ax2.plot(t, ds["viscous_power"].values, color=color, label=label)
            if "viscous_power_theory" in ds:
                ax2.plot(t, ds["viscous_power_theory"].values, "--", color=color, lw=1.0)
    ax1.set_xlabel(_time_label(study))
    ax1.set_ylabel("semi-axis a (R)")
    ax1.set_title("semi-axis a(t)")
    _legend(ax1, len(runs) + 1)
    ax2.set_xlabel(_time_label(study))
    if any_power:
        ax2.set_ylabel(f"viscous power P_v ({CASE.units['power']})")
        ax2.set_title("viscous power: SPH (solid) and 4 mu A^2 pi a b (dashed)")
        _legend(ax2, len(runs))
    else:  # inviscid: the semi-axis error instead
        for (run, ds), color in zip(runs, _run_styles(study, runs)):
            if "semi_axis_error" in ds:
                ax2.plot(ds["time"].values, ds["semi_axis_error"].values, color=color, label=_legend_label(study, run))
        ax2.set_ylabel("|a - a_exact| / R")
        ax2.set_title("semi-axis error (inviscid runs: no viscous power)")
        _legend(ax2, len(runs))
    return fig


CASE = OscillatingDrop()
