"""Taylor-Green vortex in the periodic unit square (docs/cases.md).

Exact: ``u = -U e^{bt} cos(2 pi x) sin(2 pi y)``, ``v = U e^{bt} sin(2 pi x) cos(2 pi y)``,
``p = -(rho0 U^2 / 4) e^{2bt} (cos 4 pi x + cos 4 pi y)``, ``b = -8 pi^2 / Re``.
No free surface: MG and Morris are both consistent here and must agree.

A weakly-compressible run approximates the flow at its own Mach number, which differs from
this exact solution by O(Ma^2) (sphverify.references.taylor_green_compressible, computed
spectrally). The velocity error therefore splits into ``discretisation_error_l1`` (particles
against that flow: what resolution and time step control) and ``compressibility_error_l1``
(that flow against the exact one: the model's own error, the floor no resolution removes).
"""
from __future__ import annotations

import math

import numpy as np

from solver import Box, Particles
from sphverify.cases.base import scales, Case, initial_density, Setup, check_resolution_fits, endpoint_exponential_rate, lattice, perturb
from sphverify.config import Option
from sphverify.references import taylor_green_compressible as wc_reference
from sphverify.references.taylor_green_compressible import reference_velocity
from sphverify.claims import Expectation


class TaylorGreen(Case):
    name = "taylor-green"
    description = "Taylor-Green vortex, periodic unit square (no free surface)"
    has_free_surface = False
    default_t_end = 1.0
    parameters = (
        Option("re", 100.0, float, "Reynolds number U L / nu", low=1.0, high=1e6),
        # low 1e-9: c0 = U / Ma and its square stay finite (far below it the solver's step alone is
        # far past every cost limit)
        Option("mach", 0.1, float, "Mach number U / c0", low=1e-9, high=0.3),
        Option("reference", "weakly-compressible", str, "also measure against the weakly-compressible flow at "
               "this Mach number (discretisation_error_l1, compressibility_error_l1; computed spectrally once "
               "per flow and kept in the cache folder: the first run of a flow marches it, about 3 s per unit "
               "time at Re 100, Ma 0.1 on one quiet core, longer at low Ma or above Re 150; every later run of "
               "that flow, any t_end or outputs, loads it: 0.17 s of CPU at resolution 40 with 51 outputs, "
               "0.5-1 s of wall time at a load of 8 on 2 cores, measured), or none",
               choices=("weakly-compressible", "none")),
    )
    # Quinlan et al. (2006): O(h^2) at fixed large h/dx until the dx/h floor
    # the discretisation error converges to the weakly-compressible flow, the velocity error only
    # down to its O(Ma^2) floor (compressibility_error_l1)
    expected_order = {"velocity_error_l1": 2.0, "discretisation_error_l1": 2.0}
    expectations = (
        # the claim (sphverify.claims): |ratio - 1| falls along the study's paths
        Expectation("tg.decay-rate", "decay_rate_ratio", min_t_end=0.5),
    )
    # measured quantities shown without a verdict, with why (docs/cases.md, "Pressure error")
    diagnostics = {
        "pressure_error_l1": (
            "diagnostic, no verdict. With the linear EOS p = c0^2 (rho - rho0) + p_b the pressure error is c0^2 times "
            "the density error, and it is divided by max |p_exact| = rho0 U^2 e^(2bt) / 2, which decays five-fold by "
            "t = 1 at Re 100: a density error delta = |rho - rho_exact| / rho0 reads as 2 delta / (Ma^2 e^(2bt)) "
            "(about 970 delta at t = 1, Ma 0.1). The measured 1.1e-3 to 1.7e-3 of SPH density noise (no density "
            "diffusion in this study; Antuono et al. 2010, doi:10.1016/j.cpc.2009.11.002, introduce the diffusive "
            "term against exactly this noise) is therefore 100-170 % of max |p_exact|. Theory gives no bound for the "
            "noise of this scheme; the acoustic start-up from the incompressible pressure (dp/dt = 2 b p is not "
            "matched at t = 0) accounts for about 2 |b| L / (2 pi c0) = 2.5 % of p at the start. The mean pressure "
            "is removed, so the background pressure and the mean density drift (shifting moves particles off the "
            "lattice, where sum_i V_i <div u>_i is no longer zero) do not enter it."),
    }
    metric_kinds = {"velocity_error_l1": "error", "pressure_error_l1": "error", "decay_rate_ratio": "ratio",
                    "max_speed_ratio": "ratio", "discretisation_error_l1": "error",
                    "compressibility_error_l1": "error"}
    units = scales(length="L", time="L/U", density="rho0", rate="U/L")
    metric_attrs = {
        "velocity_error_l1": ("relative L1 velocity error sum |u - u_exact| / sum |u_exact|", "1"),
        "discretisation_error_l1": ("relative L1 distance from the weakly-compressible flow at the run's Mach "
                                    "number, sum |u - u_wc| / sum |u_exact| (spectral reference)", "1"),
        "compressibility_error_l1": ("relative L1 error of the weakly-compressible flow itself, "
                                     "sum |u_wc - u_exact| / sum |u_exact|: the O(Ma^2) floor", "1"),
        "max_speed_exact": ("exact maximum speed U e^{bt}", "speed"),
        "pressure_error_l1": ("L1 error of the mean-free pressure, relative to max |p_exact|", "1"),
        "decay_rate": ("fitted decay rate of the maximum speed", "rate"),
        "decay_rate_exact": ("exact decay rate b = -8 pi^2 / Re", "rate"),
        "decay_rate_ratio": ("fitted decay rate / exact decay rate", "1"),
    }
    U = 1.0
    L = 1.0
    rho0 = 1.0

    # work-precision (sphverify.bench.workprecision): t_end 0.08, before the lattice starts to disorder
    # (the error rises from t ~ 0.09 at h/dx 2, measured), error max over 16 outputs because the
    # acoustic transient makes the error at one instant depend on its phase (t = 0.1, h/dx 2:
    # 0.0078 at resolution 16 but 0.0176 at 24)
    workprecision_metric = ("velocity_error_l1", "max")
    workprecision_options = dict(t_end=0.08, n_outputs=16, background_pressure=1.0)
    # stability probe (sphverify.stability): t_end 0.1 = one acoustic crossing of the box; a
    # res-20 lattice disorders after t ~ 0.15 at every CFL (velocity error 0.16 at 0.15, 0.5 at
    # 0.2, measured), which is accuracy, not time-step stability
    stability_probe = dict(options=dict(resolution=20, hdx=1.5, t_end=0.1, n_outputs=10, background_pressure=1.0),
                           energy_scale="kinetic", metric="velocity_error_l1", metric_bound=0.2,
                           note="E_scale = E_k(0); metric max_t velocity_error_l1 < 0.2")
    # the report: convergence panels (|ratio - 1| metrics are the report's derived errors) and run table
    # compressibility_error_l1 is the model's own error (no order to fit): the run table and the
    # error-budget table show it
    report_metrics = ("velocity_error_l1", "discretisation_error_l1", "pressure_error_l1", "decay_rate_error")
    report_scalars = ("final_velocity_error_l1", "final_discretisation_error_l1", "final_compressibility_error_l1",
                      "final_pressure_error_l1", "decay_rate_ratio")

    def report_figure(self, study, runs):
        return taylor_green_figure(study, runs)

    def validate(self, config):
        check_resolution_fits(config, self.L, "periodic box")

    #: Wall time the weakly-compressible reference may still need (estimated before any work,
    #: the mode ladder and the measured cost of a step included) before a run is refused without
    #: --allow-large: 2 minutes, 2.5x the longest first march of a default study (Ma 0.05 to
    #: t = 1, 4,480 steps, 49 s at 11 ms a step under a load of 8 on 2 cores, measured).
    reference_budget_s = 120.0

    def reference_cost(self, config):
        """Refuse (one line, before any work) a reference estimated to take longer than
        ``reference_budget_s``; otherwise ``(steps, what)`` for the shared check (the 48-mode
        equivalent steps at 2.2 ms, which are then below its limit)."""
        if config.reference != "weakly-compressible":
            return None
        from sphverify.config import ConfigError

        cost = wc_reference.estimate_cost(config.re, config.mach, config.eos, config.t_end,
                                          budget_s=self.reference_budget_s)
        what = f"the weakly-compressible reference ({cost.describe()}; --reference none leaves it out)"
        if cost.seconds > self.reference_budget_s:
            raise ConfigError(f"--reference: at --re {config.re:g} --mach {config.mach:g} --t-end {config.t_end:g} "
                              f"{what}, above the limit of {self.reference_budget_s:g} s; pass --reference none, "
                              "or --allow-large (or set SPHVERIFY_ALLOW_LARGE=1) to run it anyway")
        return (cost.seconds / 2.2e-3, what)

    @staticmethod
    def reference_seconds() -> float:
        """Wall seconds this process has spent evaluating the reference (the runner's clock)."""
        return wc_reference.seconds_spent()

    def decay_rate(self, re):
        return -8.0 * math.pi**2 / re

    def exact_velocity(self, pos, t, re):
        x, y = pos[:, 0], pos[:, 1]
        a = self.U * math.exp(self.decay_rate(re) * t)
        k = 2.0 * math.pi / self.L
        return np.column_stack([-a * np.cos(k * x) * np.sin(k * y), a * np.sin(k * x) * np.cos(k * y)])

    def velocity_error_l1(self, pos, vel, t, re) -> float:
        """Relative L1 vector velocity error ``sum_i |u_i - u_exact(x_i, t)| / sum_i |u_exact|``
        of particles at ``pos`` (N x 2) with velocities ``vel`` (the one formula: ``metrics``
        and the peer benchmark, ``sphverify.bench.peer``, both call it)."""
        ue = self.exact_velocity(pos, t, re)
        return relative_l1(vel, ue, ue)

    def compressible_velocity(self, pos, t, re, mach, eos="linear"):
        """Velocity of the weakly-compressible flow at Mach ``mach`` (the spectral reference)."""
        return reference_velocity(re, mach, eos, pos, t)

    def exact_pressure(self, pos, t, re):
        x, y = pos[:, 0], pos[:, 1]
        k = 4.0 * math.pi / self.L
        return -(self.rho0 * self.U**2 / 4.0) * math.exp(2.0 * self.decay_rate(re) * t) * (
            np.cos(k * x) + np.cos(k * y))

    def setup(self, config) -> Setup:
        n = int(round(config.resolution * self.L))
        dx = self.L / n
        pos = perturb(lattice(n, n, dx), dx, config.perturbation, config.seed)
        pos %= self.L
        c0 = self.U / config.mach
        vel = self.exact_velocity(pos, 0.0, config.re)
        p = self.exact_pressure(pos, 0.0, config.re)
        rho = initial_density(p, config, c0, self.rho0)
        particles = Particles(pos=pos, vel=vel, rho=rho, volume=dx * dx)
        box = Box((0.0, 0.0), (self.L, self.L), (True, True))
        mu = self.rho0 * self.U * self.L / config.re
        return Setup(particles=particles, box=box, h=config.hdx * dx, dx=dx, c0=c0, rho0=self.rho0,
                     viscosity_mu=mu, attrs={"decay_rate_exact": self.decay_rate(config.re)})

    def metrics(self, sim, t, config):
        re = config.re
        pos, vel = sim.state.pos, sim.state.vel
        ue = self.exact_velocity(pos, t, re)
        err = relative_l1(vel, ue, ue)  # = velocity_error_l1, without evaluating ue twice
        _, _, p = sim.fields(sim.state)
        pe = self.exact_pressure(pos, t, re)
        p_num = p - p.mean()
        perr = np.abs(p_num - (pe - pe.mean())).mean() / np.abs(pe).max()
        out = {
            "velocity_error_l1": float(err),
            "max_speed_exact": self.U * math.exp(self.decay_rate(re) * t),
            "pressure_error_l1": float(perr),
        }
        if config.reference == "weakly-compressible":
            uwc = self.compressible_velocity(pos, t, re, config.mach, config.eos)
            out["discretisation_error_l1"] = relative_l1(vel, uwc, ue)
            out["compressibility_error_l1"] = relative_l1(uwc, ue, ue)
        return out

    def summary(self, times, series, config):
        # from the first and the last output (t = 0 and t_end): a fit over every output would
        # change with the number of outputs, a result must not (docs/output_timing.md)
        rate = endpoint_exponential_rate(times, series["max_speed"])
        b = self.decay_rate(config.re)
        return {"decay_rate": rate, "decay_rate_exact": b, "decay_rate_ratio": rate / b}


def relative_l1(vel, target, exact) -> float:
    """``sum_i |vel_i - target_i| / sum_i |exact_i|`` (vectors N x 2): the case's one L1 formula;
    normalised by the exact flow so that the three errors add up by the triangle inequality."""
    return float(np.hypot(*(np.asarray(vel) - np.asarray(target)).T).sum() / np.hypot(*np.asarray(exact).T).sum())


# --------------------------------------------------------------------------------------------
# Report


def taylor_green_figure(study, runs):
    """The report's figure of this case's time series (every ok or unstable run of a study)."""
    from sphverify.report.figures import legend as _legend, legend_label as _legend_label, run_styles as _run_styles, time_label as _time_label, new_figure, tidy_log_axes

    fig = new_figure(f"{study.name}: Taylor-Green decay", "max speed against the exact U exp(-8 pi^2 t / Re)")
    ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    exact_drawn = False
    for (run, ds), color in zip(runs, _run_styles(study, runs)):
        t = ds["time"].values
        if "max_speed" in ds:
            ax1.plot(t, ds["max_speed"].values, color=color, label=_legend_label(study, run))
        if "max_speed_exact" in ds:
            if not exact_drawn:
                ax1.plot(t, ds["max_speed_exact"].values, "k--", lw=1.2, label="exact", zorder=5)
                exact_drawn = True
            if "max_speed" in ds:
                ax2.plot(t, ds["max_speed"].values / ds["max_speed_exact"].values - 1.0, color=color,
                         label=_legend_label(study, run))
    ax1.set_yscale("log")
    tidy_log_axes(ax1)
    ax1.set_xlabel(_time_label(study))
    ax1.set_ylabel("max |u| (U)")
    ax1.set_title("max speed")
    _legend(ax1, len(runs) + 1)
    ax2.axhline(0, color="k", lw=0.6)
    ax2.set_xlabel(_time_label(study))
    ax2.set_ylabel("max |u| / max |u|_exact - 1")
    ax2.set_title("relative deviation from the exact decay")
    _legend(ax2, len(runs))
    return fig


CASE = TaylorGreen()
