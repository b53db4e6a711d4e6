"""Hydrostatic column (docs/cases.md): water of depth H at rest under gravity.

Mirror-ghost bottom (and optional side walls), periodic in x by default, ``c0 = 10 sqrt(g H)``.
Reference: the weakly-compressible hydrostatic state of the linear EOS,
``rho(y) = rho0 exp(g (H' - y) / c0^2)``, ``p = c0^2 (rho - rho0)``, whose surface ``H'`` follows
from mass conservation, and its incompressible limit ``p = rho0 g (H - y)``. Expected: without
density diffusion the state is held; Molteni-Colagrossi diffusion drifts near the surface;
Antuono's corrected form holds it.
"""
from __future__ import annotations

import math

import numpy as np

from solver import Box, Gravity, Particles, registry
from solver.walls import Wall
from sphverify.cases.base import scales, Case, initial_density, Setup, lattice, perturb
from sphverify.claims import Expectation
from sphverify.config import ConfigError, Option


class HydrostaticColumn(Case):
    name = "hydrostatic"
    description = "hydrostatic water column, mirror-ghost bottom (free surface, gravity, walls)"
    has_free_surface = True
    default_t_end = 20.0  # in units of sqrt(H/g) (H = g = 1)
    parameters = (
        Option("depth", 1.0, float, "water depth H", low=0.0, high=100.0, low_open=True),
        Option("width", 1.0, float, "tank width W", low=0.0, high=100.0, low_open=True),
        Option("gravity", 1.0, float, "gravity g", low=0.0, high=100.0, low_open=True),
        Option("side_walls", False, bool, "mirror side walls instead of periodicity in x"),
        Option("mach", 0.1, float, "sqrt(g H) / c0", low=0.0, high=0.3, low_open=True),
    )
    units = scales(length="H", time="sqrt(H/g)", density="rho0", rate="sqrt(g/H)")
    metric_attrs = {
        "pressure_error_l2_interior": ("RMS pressure error against the weakly-compressible state, interior, "
                                       "relative to rho0 g H", "1"),
        "pressure_error_l2_surface_layer": ("RMS pressure error, within one support of the surface, relative to "
                                            "rho0 g H", "1"),
        "pressure_error_l2_wall_layer": ("RMS pressure error, within one support of the bottom, relative to rho0 g H",
                                         "1"),
        "pressure_error_linf": ("largest pressure error, relative to rho0 g H", "1"),
        "pressure_error_l2_interior_incompressible": ("RMS interior pressure error against rho0 g (H - y), relative to "
                                                      "rho0 g H", "1"),
        "max_displacement": ("largest particle displacement from the start", "length"),
        "surface_drift": ("mean vertical displacement of the top layer", "length"),
        "final_pressure_error_l2_interior": ("RMS interior pressure error at t_end, relative to rho0 g H", "1"),
        "final_max_displacement": ("largest particle displacement at t_end", "length"),
        "max_kinetic_energy": ("largest kinetic energy over the run (spurious currents)", "energy"),
    }
    rho0 = 1.0

    expectations = (
        Expectation("hydro.antuono-pressure", "pressure_error_l2_interior", where=(("diffusion", "antuono"),)),
        Expectation("hydro.antuono-still", "max_displacement", where=(("diffusion", "antuono"),)),
        Expectation("hydro.mc-drift", "max_displacement", where=(("diffusion", "molteni-colagrossi"),)),
    )
    metric_kinds = {"pressure_error_l2_interior": "error", "pressure_error_l2_surface_layer": "error",
                    "pressure_error_l2_wall_layer": "error", "pressure_error_linf": "error",
                    "max_displacement": "error", "surface_drift": "error", "max_kinetic_energy": "error",
                    "final_pressure_error_l2_interior": "error", "final_max_displacement": "error"}

    # stability probe (sphverify.stability): t_end 3 = 30 acoustic depth crossings
    stability_probe = dict(options=dict(resolution=10, hdx=1.5, t_end=3.0, n_outputs=10),
                           energy_scale="hydrostatic", metric="max_displacement", metric_bound=0.1,
                           note="E_scale = rho0 g H^2 W / 2; metric max_t max_displacement < 0.1 H")
    # the report: convergence panels (|ratio - 1| metrics are the report's derived errors) and run table
    report_metrics = ("pressure_error_l2_interior", "pressure_error_l2_surface_layer", "pressure_error_linf",
                      "max_displacement")
    report_scalars = ("final_pressure_error_l2_interior", "final_pressure_error_l2_surface_layer",
                      "final_max_displacement", "max_kinetic_energy")

    def report_figure(self, study, runs):
        return hydrostatic_figure(study, runs)

    def validate(self, config):
        if config.eos != "linear":
            raise ConfigError("--eos: the hydrostatic reference is derived for the linear EOS; use --eos linear")
        reach = (registry.kernels[config.kernel].cls.support + (config.skin or 0.0)) * config.hdx / config.resolution
        if not config.side_walls and config.width <= 2 * reach:
            raise ConfigError(f"--width: {config.width:g} must exceed two kernel supports ({2 * reach:.3g}) "
                              "for the periodic tank; raise --resolution or --width")
        if config.depth * config.resolution < 6:
            raise ConfigError(f"--resolution: fewer than 6 particles over the depth; use >= {math.ceil(6 / config.depth)}")

    def c0(self, config):
        return math.sqrt(config.gravity * config.depth) / config.mach

    def surface_height(self, config, mass_per_width):
        """``H'`` with ``int_0^H' rho0 exp(g (H' - y)/c0^2) dy = M``."""
        c2 = self.c0(config) ** 2
        return c2 / config.gravity * math.log(1.0 + mass_per_width * config.gravity / (self.rho0 * c2))

    def reference_pressure(self, y, config, h_surface):
        c2 = self.c0(config) ** 2
        return self.rho0 * c2 * (np.exp(config.gravity * (h_surface - y) / c2) - 1.0)

    def setup(self, config):
        H, W, g = config.depth, config.width, config.gravity
        nx = int(round(W * config.resolution))
        ny = int(round(H * config.resolution))
        dx = W / nx
        pos = perturb(lattice(nx, ny, dx), dx, config.perturbation, config.seed)
        pos[:, 1] = np.clip(pos[:, 1], 0.05 * dx, None)
        c0 = self.c0(config)
        p = self.rho0 * g * (H - pos[:, 1])
        rho = initial_density(p, config, c0, self.rho0)
        vol = dx * dx
        self._mass_per_width = float(np.sum(rho * vol) / W)
        self._h_surface = self.surface_height(config, self._mass_per_width)
        self._pos0 = pos.copy()
        walls = [Wall(1, 0.0, 1)]
        if config.side_walls:
            walls += [Wall(0, 0.0, 1), Wall(0, W, -1)]
        box = Box((0.0, -1.0), (W, H + 2.0), (not config.side_walls, False))
        return Setup(particles=Particles(pos=pos, vel=np.zeros_like(pos), rho=rho, volume=vol), box=box,
                     h=config.hdx * dx, dx=dx, c0=c0, rho0=self.rho0, viscosity_mu=0.0,
                     body_force=Gravity(g=g), free_surface=True, walls=tuple(walls),
                     attrs={"surface_height_reference": self._h_surface})

    def metrics(self, sim, t, config):
        fields = sim.current_fields()
        pos, p = fields["pos"], fields["pressure"]
        y = pos[:, 1]
        scale = self.rho0 * config.gravity * config.depth
        support = sim.radius
        p_ref = self.reference_pressure(y, config, self._h_surface)
        p_inc = self.rho0 * config.gravity * (config.depth - y)
        err = (p - p_ref) / scale
        surface = y > self._h_surface - support
        wall = y < support
        interior = ~surface & ~wall

        def l2(mask, e=err):
            return float(np.sqrt(np.mean(e[mask] ** 2))) if mask.any() else math.nan

        disp = pos - self._pos0
        if not config.side_walls:
            disp[:, 0] -= config.width * np.round(disp[:, 0] / config.width)
        top = self._pos0[:, 1] > config.depth - support
        return {
            "pressure_error_l2_interior": l2(interior),
            "pressure_error_l2_surface_layer": l2(surface),
            "pressure_error_l2_wall_layer": l2(wall),
            "pressure_error_linf": float(np.max(np.abs(err))),
            "pressure_error_l2_interior_incompressible": l2(interior, (p - p_inc) / scale),
            "max_displacement": float(np.max(np.hypot(disp[:, 0], disp[:, 1]))),
            "surface_drift": float(np.mean(disp[top, 1])),
        }

    def summary(self, times, series, config):
        return {
            "final_pressure_error_l2_interior": float(series["pressure_error_l2_interior"][-1]),
            "final_max_displacement": float(series["max_displacement"][-1]),
            "max_kinetic_energy": float(np.max(series["kinetic_energy"])),
        }


# --------------------------------------------------------------------------------------------
# Report


def hydrostatic_figure(study, runs):
    """The report's figure of this case's time series (every ok or unstable run of a study)."""
    from sphverify.report.figures import legend as _legend, legend_label as _legend_label, positive as _positive, run_styles as _run_styles, time_label as _time_label, new_figure, tidy_log_axes

    fig = new_figure(f"{study.name}: hydrostatic column", "pressure error per layer (vs the weakly-compressible "
                     "hydrostatic state, / rho0 g H) and particle drift")
    panels = (("pressure_error_l2_interior", "pressure error, interior (L2)", True),
              ("pressure_error_l2_surface_layer", "pressure error, surface layer (L2)", True),
              ("pressure_error_l2_wall_layer", "pressure error, wall layer (L2)", True),
              ("pressure_error_linf", "pressure error (Linf)", True),
              ("max_displacement", "max particle displacement (H)", True),
              ("surface_drift", "mean vertical drift of the top layer (H)", False))
    for k, (name, title, log) in enumerate(panels):
        ax = fig.add_subplot(2, 3, k + 1)
        drawn = 0
        for (run, ds), color in zip(runs, _run_styles(study, runs)):
            if name in ds:
                v = ds[name].values
                ax.plot(ds["time"].values, v, color=color, label=_legend_label(study, run))
                drawn += 1
        if log and drawn and _positive([v for _, ds in runs if name in ds for v in ds[name].values]):
            ax.set_yscale("log")
            tidy_log_axes(ax)
        ax.set_title(title)
        ax.set_xlabel(_time_label(study))
        ax.set_ylabel(title.split(" (")[0] if "(" in title else title)
        if drawn:
            _legend(ax, drawn)
        else:
            ax.text(0.5, 0.5, f"no {name}", transform=ax.transAxes, ha="center")
    return fig


CASE = HydrostaticColumn()
