"""Viscous standing wave (docs/cases.md): one wavelength, periodic in x, free-slip bottom.

Start from a flat surface (still level y = 0, bottom y = -H) and the linear potential-flow
velocity of a standing wave of amplitude A, ``phi = (A omega0 / k) cosh(k(y+H)) / sinh(kH)
cos(kx)`` (elevation ``A sin(omega0 t)`` at x = 0 in the inviscid limit), with hydrostatic
pressure.

References (``sphverify.references.standing_wave``):

* headline: the exact linearised initial-value solution from this very start
  (``reference_ivp``: tabulated in ``reference_data/standing_wave_ivp.csv`` for the studies'
  parameters, else solved directly). The start is not the damped normal mode, so even an exact
  solver does not decay at the mode's rate over a few periods (at Re 100, the IVP scores 0.989
  on the mode's rate). Every fit below is applied to the SPH series and, on the same times and
  window, to the IVP's; ``*_ratio`` is SPH over IVP (an exact solver scores 1);
* second: the damped normal mode ``s = -gamma + i omega`` (``reference_mode``), ratios
  ``*_ratio_mode``.

Fitted quantities:

* wave energy ``W = E_k + (E_p - E_p(0)) + (E_c - E_c(0))`` from the run's recorded
  diagnostics (``kinetic_energy``, ``potential_energy``, ``internal_energy``). The compressive
  energy E_c must be counted: gravity compresses the fluid, and E_c swings by ~20 % of the wave
  energy, in antiphase with E_p. Decay rate: least-squares line through the one-period
  running mean of ``log W`` (period ``pi / omega`` of the energy): for a signal
  ``e^{-2 gamma t} P(t)`` with P periodic that running mean is exactly linear, so the normal
  mode scores exactly 1 (a plain fit of log W is biased by the energy's 2 omega oscillation);
  ``decay_rate`` is half the energy rate (an amplitude rate, as gamma);
* elevation at the antinode x = 0: least-squares fit of ``a e^{-d t} sin(w t)``.

The fit window is [0, t_end], cut where the IVP wave energy falls below ``ENERGY_FLOOR`` of its
start (the SPH signal is then at its noise level; long runs) and before the first
non-positive SPH wave energy, if any (``energy_fit_end``). Theory (lecture): MG gives the
right dissipation as h -> 0, Morris about half of it for this potential flow. No convergence
order is predicted for these ratios.
"""
from __future__ import annotations

import math

import numpy as np

from solver import Box, Gravity, Particles, registry
from solver.walls import Wall
from sphverify.cases.base import scales, Case, initial_density, Setup, lattice, perturb
from sphverify.config import ConfigError, Option
from sphverify.claims import Expectation
from sphverify.references import standing_wave as ref

#: The fit window ends where the exact wave energy is below this fraction of its start.
ENERGY_FLOOR = 1e-3
#: At least this many energy periods in the window for an energy fit.
MIN_ENERGY_PERIODS = 2


def wave_energy(series: dict) -> np.ndarray:
    """``E_k + (E_p - E_p(0)) + (E_c - E_c(0))`` from the recorded diagnostics (first sample = t 0)."""
    ek, ep, ec = (np.asarray(series[k], dtype=float) for k in ("kinetic_energy", "potential_energy", "internal_energy"))
    return ek + (ep - ep[0]) + (ec - ec[0])


def energy_decay_rate(times, energy, period: float) -> float:
    """Amplitude decay rate of ``energy ~ e^{-2 rate t} P(t)``: least-squares slope of the
    one-period running mean of log energy (a cubic spline of the samples, integrated exactly)
    over the sample times t with t + period inside the samples, divided by -2. Exact for any
    P of period ``period``. NaN if an energy is <= 0 or there are fewer than 3 such times."""
    t = np.asarray(times, dtype=float)
    e = np.asarray(energy, dtype=float)
    if len(t) < 4 or not np.all(e > 0) or not np.all(np.isfinite(e)):
        return math.nan
    from scipy.interpolate import CubicSpline

    antiderivative = CubicSpline(t, np.log(e)).antiderivative()
    start = t[t + period <= t[-1] * (1 + 1e-12)]
    if len(start) < 3:
        return math.nan
    running_mean = (antiderivative(start + period) - antiderivative(start)) / period
    return float(-0.5 * np.polyfit(start, running_mean, 1)[0])


def elevation_fit(times, eta, guess) -> tuple[float, float]:
    """``(decay rate d, frequency w)`` of the least-squares fit ``a e^{-d t} sin(w t)``
    (``guess = (a, d, w)``); NaNs if the fit fails."""
    try:
        from scipy.optimize import curve_fit

        popt, _ = curve_fit(lambda t, a, d, w: a * np.exp(-d * t) * np.sin(w * t), np.asarray(times, float),
                            np.asarray(eta, float), p0=guess, maxfev=20000)
    except (RuntimeError, ValueError):
        return math.nan, math.nan
    return float(popt[1]), float(abs(popt[2]))


class StandingWave(Case):
    name = "standing-wave"
    description = "viscous standing wave, periodic in x, free-slip bottom (free surface, gravity)"
    has_free_surface = True
    default_t_end = 5.0  # about 2 periods at H/lambda = 0.5 (T0 = 2.51)
    parameters = (
        Option("re", 100.0, float, "Reynolds number sqrt(g lambda^3) / nu", low=1.0, high=1e7),
        Option("amplitude", 0.1, float, "wave steepness k A", low=0.0, high=0.5, low_open=True),
        Option("depth", 0.5, float, "depth over wavelength H / lambda", low=0.05, high=5.0),
        Option("gravity", 1.0, float, "gravity g", low=0.0, high=100.0, low_open=True),
        Option("mach", 0.1, float, "sqrt(g H) / c0", low=0.0, high=0.3, low_open=True),
    )
    # no convergence order is predicted for these ratios
    expected_order: dict = {}
    # exact values (the IVP pushed through ``summary``): ratios 1, the fits' disagreement 0. The
    # ``*_ratio_mode`` ratios are not listed: an exact solver does not score 1 on them (the IVP's
    # own values are ``decay_rate_ivp / decay_rate_mode`` etc., 0.989 at Re 100)
    metric_kinds = {"decay_rate_ratio": "ratio", "decay_rate_elevation_ratio": "ratio", "frequency_ratio": "ratio",
                    "decay_rate_fits_disagreement": "error", "decay_rate_elevation_error": "error"}
    # claims of sphverify.claims: convergence of each metric's distance from its exact value
    expectations = (
        Expectation("wave.mg-decay", "decay_rate_ratio", where=(("viscosity", "mg"),)),
        Expectation("wave.mg-decay", "decay_rate_elevation_ratio", where=(("viscosity", "mg"),)),
        Expectation("wave.morris-decay", "decay_rate_elevation_ratio", where=(("viscosity", "morris"),)),
        Expectation("wave.frequency", "frequency_ratio", where=(("viscosity", "mg"),)),
        Expectation("wave.fit-agreement", "decay_rate_fits_disagreement", where=(("viscosity", "mg"),)),
    )
    units = scales(length="lambda", time="sqrt(lambda/g)", density="rho0", rate="sqrt(g/lambda)")
    metric_attrs = {
        "surface_elevation_probe": ("surface elevation at the antinode x = 0", "length"),
        "mechanical_energy": ("E_k + E_p - E_p(rest) (without the compressive energy)", "energy"),
        "surface_elevation_ivp": ("exact linearised initial-value solution: elevation at x = 0", "length"),
        "wave_energy_ivp": ("exact linearised initial-value solution: wave energy", "energy"),
        "decay_rate": ("fitted amplitude decay rate from the wave energy (compressive energy counted)", "rate"),
        "decay_rate_ivp": ("the same fit of the exact initial-value solution's wave energy", "rate"),
        "decay_rate_mode": ("damped normal mode: amplitude decay rate gamma", "rate"),
        "frequency_mode": ("damped normal mode: angular frequency omega", "rate"),
        "frequency_inviscid": ("inviscid angular frequency omega0 = sqrt(g k tanh kH)", "rate"),
        "energy_fit_end": ("end of the energy fit's window", "time"),
        "decay_rate_elevation": ("decay rate fitted to the elevation probe", "rate"),
        "decay_rate_elevation_ivp": ("the same fit of the exact initial-value solution's elevation", "rate"),
        "frequency": ("angular frequency fitted to the elevation probe", "rate"),
        "frequency_ivp": ("the same fit of the exact initial-value solution's elevation", "rate"),
        "decay_rate_ratio": ("energy-fit decay rate / the exact solution's", "1"),
        "decay_rate_elevation_ratio": ("elevation-fit decay rate / the exact solution's", "1"),
        "frequency_ratio": ("fitted frequency / the exact solution's", "1"),
        "decay_rate_ratio_mode": ("energy-fit decay rate / normal-mode gamma", "1"),
        "decay_rate_elevation_ratio_mode": ("elevation-fit decay rate / normal-mode gamma", "1"),
        "frequency_ratio_mode": ("fitted frequency / normal-mode omega", "1"),
        "decay_rate_fits_disagreement": ("|energy-fit rate / elevation-fit rate - 1|", "1"),
        "decay_rate_elevation_error": ("|elevation-fit decay rate / the exact solution's - 1|", "1"),
    }
    wavelength = 1.0
    rho0 = 1.0

    # the report: convergence panels (|ratio - 1| metrics are the report's derived errors) and run table
    report_metrics = ("decay_rate_error", "decay_rate_elevation_error", "frequency_error")
    report_scalars = ("decay_rate_ratio", "decay_rate_elevation_ratio", "frequency_ratio", "decay_rate_ratio_mode",
                      "decay_rate_elevation_ratio_mode", "decay_rate_fits_disagreement")

    def report_figure(self, study, runs):
        return standing_wave_figure(study, runs)

    def validate(self, config):
        if config.resolution * config.depth * self.wavelength < 6:
            raise ConfigError("--resolution: fewer than 6 particles over the depth")
        reach = (registry.kernels[config.kernel].cls.support + (config.skin or 0.0)) * config.hdx / config.resolution
        if self.wavelength <= 2 * reach:
            raise ConfigError("--resolution: the wavelength must exceed two kernel supports; raise it")

    def _k(self):
        return 2 * math.pi / self.wavelength

    def setup(self, config):
        k, H, g = self._k(), config.depth * self.wavelength, config.gravity
        nx = int(round(config.resolution * self.wavelength))
        ny = int(round(config.resolution * H))
        dx = self.wavelength / nx
        pos = lattice(nx, ny, dx, origin=(0.0, -H))
        pos = perturb(pos, dx, config.perturbation, config.seed)
        pos[:, 1] = np.clip(pos[:, 1], -H + 0.05 * dx, -0.05 * dx)
        amp = config.amplitude / k
        omega0 = math.sqrt(g * k * math.tanh(k * H))
        x, y = pos[:, 0], pos[:, 1]
        shk = math.sinh(k * H)
        u = -amp * omega0 * np.cosh(k * (y + H)) / shk * np.sin(k * x)
        v = amp * omega0 * np.sinh(k * (y + H)) / shk * np.cos(k * x)
        c0 = math.sqrt(g * H) / config.mach
        p = -self.rho0 * g * y
        rho = initial_density(p, config, c0, self.rho0)
        nu = math.sqrt(g * self.wavelength**3) / config.re
        self._probe_halfwidth = dx
        self._output_times = np.linspace(0.0, config.t_end, config.n_outputs + 1)
        self._prepare_references(config)
        box = Box((0.0, -H - 1.0), (self.wavelength, 1.0), (True, False))
        gamma, omega = self._mode
        return Setup(particles=Particles(pos=pos, vel=np.column_stack([u, v]), rho=rho, volume=dx * dx), box=box,
                     h=config.hdx * dx, dx=dx, c0=c0, rho0=self.rho0, viscosity_mu=self.rho0 * nu,
                     body_force=Gravity(g=g), free_surface=True, walls=(Wall(1, -H, 1),),
                     attrs={"decay_rate_mode": gamma, "frequency_mode": omega})

    def _prepare_references(self, config):
        """Normal mode and the IVP at the run's output times (setup, or a summary without setup)."""
        self._config_key = (config.re, config.depth, config.amplitude, config.gravity)
        self._mode = ref.reference_mode(config.re, config.depth, config.gravity, self.wavelength)
        if not hasattr(self, "_output_times") or self._output_times[-1] != config.t_end:
            self._output_times = np.linspace(0.0, config.t_end, config.n_outputs + 1)
        self._ivp = self.reference_solution(self._output_times, config)

    def reference_solution(self, times, config) -> dict:
        """The exact linearised initial-value solution (``elevation`` at x = 0, ``wave_energy``
        per wavelength) at ``times``, in the case's units (rho0 = 1, lambda = 1, gravity g)."""
        return ref.reference_ivp(config.re, config.depth, config.amplitude, times, g=config.gravity,
                                 wavelength=self.wavelength, rho0=self.rho0)

    def _ivp_at(self, times, config) -> dict:
        times = np.asarray(times, dtype=float)
        ivp = getattr(self, "_ivp", None)
        same_config = getattr(self, "_config_key", None) == (config.re, config.depth, config.amplitude, config.gravity)
        if ivp is not None and same_config and len(ivp["t"]) == len(times) and np.allclose(ivp["t"], times, rtol=0,
                                                                                            atol=1e-9):
            return ivp
        return self.reference_solution(times, config)

    def metrics(self, sim, t, config):
        pos = sim.state.pos
        # elevation at the antinode x = 0: top particle of the column |x| < dx (periodic),
        # relative to the initial top row (at -dx/2)
        xw = np.minimum(pos[:, 0] % self.wavelength, self.wavelength - pos[:, 0] % self.wavelength)
        column = xw < self._probe_halfwidth
        top = float(np.max(pos[column, 1])) if column.any() else math.nan
        m, vel = sim.mass, sim.state.vel
        ek = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", vel, vel)))
        ep = float(np.sum(m * config.gravity * pos[:, 1]))
        # the rest state is the initial (flat) one; from the initial positions, so that a run
        # resumed from a checkpoint needs no memory of t = 0
        pos0 = sim.particles.pos[sim.ids]
        ep_rest = float(np.sum(m * config.gravity * pos0[:, 1]))
        x0 = np.minimum(pos0[:, 0] % self.wavelength, self.wavelength - pos0[:, 0] % self.wavelength)
        top0 = float(np.max(pos0[x0 < self._probe_halfwidth, 1]))
        ivp = self._ivp_at([t], config) if not self._on_output_grid(t) else None
        if ivp is None:
            j = int(np.argmin(np.abs(self._ivp["t"] - t)))
            eta_ivp, w_ivp = float(self._ivp["elevation"][j]), float(self._ivp["wave_energy"][j])
        else:
            eta_ivp, w_ivp = float(ivp["elevation"][0]), float(ivp["wave_energy"][0])
        # mechanical_energy leaves out the compressive energy (the fits use wave_energy(series))
        return {"surface_elevation_probe": top - top0, "mechanical_energy": ek + ep - ep_rest,
                "surface_elevation_ivp": eta_ivp, "wave_energy_ivp": w_ivp}

    def _on_output_grid(self, t) -> bool:
        ivp = getattr(self, "_ivp", None)
        return ivp is not None and float(np.min(np.abs(ivp["t"] - t))) <= 1e-9 * max(1.0, abs(t))

    def summary(self, times, series, config):
        if getattr(self, "_config_key", None) != (config.re, config.depth, config.amplitude, config.gravity):
            self._prepare_references(config)
        gamma, omega = self._mode
        times = np.asarray(times, dtype=float)
        ivp = self._ivp_at(times, config)
        w_sph, eta = wave_energy(series), np.asarray(series["surface_elevation_probe"], dtype=float)
        w_ivp, eta_ivp = np.asarray(ivp["wave_energy"]), np.asarray(ivp["elevation"])
        k = self._k()
        out = {"decay_rate_mode": gamma, "frequency_mode": omega,
               "frequency_inviscid": math.sqrt(config.gravity * k * math.tanh(k * config.depth * self.wavelength))}
        # window: [0, first time the IVP energy is below the floor or the SPH energy is <= 0)
        stop = (w_ivp < ENERGY_FLOOR * w_ivp[0]) | ~(w_sph > 0)
        n = int(np.argmax(stop)) if stop.any() else len(times)
        window = slice(0, n)
        out["energy_fit_end"] = float(times[n - 1]) if n > 0 else 0.0
        period = math.pi / omega
        if n > 0 and times[n - 1] >= MIN_ENERGY_PERIODS * period:
            out["decay_rate"] = energy_decay_rate(times[window], w_sph[window], period)
            out["decay_rate_ivp"] = energy_decay_rate(times[window], w_ivp[window], period)
            out["decay_rate_ratio"] = out["decay_rate"] / out["decay_rate_ivp"]
            out["decay_rate_ratio_mode"] = out["decay_rate"] / gamma
        amp = config.amplitude / k
        d_sph, w_fit = elevation_fit(times[window], eta[window], (amp, gamma, omega))
        d_ivp, w_fit_ivp = elevation_fit(times[window], eta_ivp[window], (amp, gamma, omega))
        out.update(decay_rate_elevation=d_sph, decay_rate_elevation_ivp=d_ivp, frequency=w_fit, frequency_ivp=w_fit_ivp,
                   decay_rate_elevation_ratio=d_sph / d_ivp, decay_rate_elevation_ratio_mode=d_sph / gamma,
                   frequency_ratio=w_fit / w_fit_ivp, frequency_ratio_mode=w_fit / omega,
                   decay_rate_elevation_error=abs(d_sph / d_ivp - 1.0))
        if "decay_rate_ratio" in out:
            out["decay_rate_fits_disagreement"] = abs(out["decay_rate_ratio"] / out["decay_rate_elevation_ratio"] - 1.0)
        return out


# --------------------------------------------------------------------------------------------
# Report


def standing_wave_figure(study, runs):
    """The report's figure of this case's time series (every ok or unstable run of a study)."""
    from sphverify.report.figures import legend as _legend, legend_label as _legend_label, run_styles as _run_styles, time_label as _time_label, new_figure, tidy_log_axes

    fig = new_figure(f"{study.name}: standing wave", "wave energy and surface elevation at the antinode; "
                     "dashed: the exact linearised initial-value solution from the same start")
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    drawn_e, drawn_a = set(), set()  # exact curves once per distinct Reynolds number
    for (run, ds), color in zip(runs, _run_styles(study, runs)):
        t = ds["time"].values
        label = _legend_label(study, run)
        key = run.config.get("re")
        w = wave_energy(ds)
        if w is not None:
            ax1.plot(t, w, color=color, label=label)
        if "wave_energy_ivp" in ds and key not in drawn_e:
            ax1.plot(t, ds["wave_energy_ivp"].values, "k--", lw=1.1, zorder=5,
                     label="exact (initial-value solution)" if not drawn_e else None)
            drawn_e.add(key)
        if "surface_elevation_probe" in ds:
            ax2.plot(t, ds["surface_elevation_probe"].values, color=color, label=label)
        if "surface_elevation_ivp" in ds and key not in drawn_a:
            ax2.plot(t, ds["surface_elevation_ivp"].values, "k--", lw=1.0, zorder=5,
                     label="exact (initial-value solution)" if not drawn_a else None)
            drawn_a.add(key)
    ax1.set_yscale("log")
    tidy_log_axes(ax1)
    ax1.set_xlabel(_time_label(study))
    ax1.set_ylabel(r"$E_k + \Delta E_p + \Delta E_c$ " + f"({CASE.units['energy']})")
    ax1.set_title("wave energy, compressive energy included")
    _legend(ax1, len(runs) + 1)
    ax2.axhline(0, color="k", lw=0.6)
    ax2.set_xlabel(_time_label(study))
    ax2.set_ylabel(r"surface elevation at x = 0 ($\lambda$)")
    ax2.set_title("surface elevation probe")
    _legend(ax2, len(runs) + 1)
    return fig


CASE = StandingWave()
