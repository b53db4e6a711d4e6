"""Monaghan's elliptical drop: a free circular patch stretched by its initial velocity
(docs/external_codes.md, "The elliptical drop").

No body force. A disc of radius R starts with ``u = A0 (-x, y)`` and the pressure of that
flow, ``p = rho0 A0^2 (R^2 - r^2) / 2``; it stays an ellipse with semi-axes ``a`` (along x,
shrinking) and ``b = R^2 / a`` (area conserved), velocity ``u = A(t) (-x, y)`` and pressure
``p = P(t) (1 - x^2/a^2 - y^2/b^2)``. The semi-axes follow the ellipse ODE of the oscillating
drop (``sphverify.references.oscillating_drop``, written for ``u = A (x, -y)``) at Omega = 0
with initial strain rate ``-A0``:

    dA/dt = A^2 (b^2 - a^2) / (a^2 + b^2),   da/dt = A a    (A < 0 here),

which is the ODE of Monaghan (1994) and of PySPH's ``elliptical_drop`` example
(``dA/dt = A^2 (a^4 - 1)/(a^4 + 1)``, ``da/dt = -a A`` with R = 1 in their sign of A). The
kinetic energy is conserved, ``A^2 (a^2 + b^2) = 2 A0^2 R^2``, which the tests use as an
independent check (the time to reach ``a`` as a quadrature). Units: length R, time 1/A0,
density rho0. The centre pressure follows from the x-momentum equation on the axis,
``P = rho0 a^2 (dA/dt + A^2) / 2``.

The semi-axis ``a`` of a particle set is measured as ``R (I_xx / I_yy)^(1/4)`` from the
mass-weighted second moments about its centre of mass: with ``a b = R^2`` (incompressible
flow), and exact for particles moved by the exact flow map from any layout symmetric under
``x <-> y`` (the lattice and rings here), whatever the discrete disc's own second moment.
"""
from __future__ import annotations

import math

import numpy as np

from solver import Box, Particles
from sphverify.cases.base import Case, Setup, initial_density, scales
from sphverify.cases.oscillating_drop import drop_particles
from sphverify.cases.taylor_green import relative_l1
from sphverify.config import ConfigError, Option
from sphverify.references import oscillating_drop as ode


class EllipticalDrop(Case):
    name = "elliptical-drop"
    description = "Monaghan's elliptical drop: free disc stretched by u = A0 (-x, y), no body force (ellipse ODE)"
    has_free_surface = True
    # PySPH's example runs to 0.0076 s at A0 = 100 1/s: A0 t = 0.76, semi-axes about 0.48 and 2.1
    default_t_end = 0.76
    parameters = (
        Option("mach", 0.1, float, "Mach number R A0 / c0", low=0.0, high=0.3, low_open=True),
        Option("layout", "lattice", str, "particle layout", choices=("lattice", "rings")),
    )
    # the free surface limits integrated quantities to first order (as for the oscillating drop,
    # docs/cases.md): the surface particles' truncated kernel is an O(h) error of the pressure force
    expected_order = {"semi_axis_error": 1.0}
    metric_kinds = {"semi_axis_error": "error", "semi_axis_error_max": "error", "velocity_error_l1": "error",
                    "pressure_error_l1": "error", "kinetic_energy_ratio": "ratio"}
    units = scales(length="R", time="1/A0", density="rho0", rate="A0")
    metric_attrs = {
        "semi_axis_a": ("semi-axis a along x, R (I_xx / I_yy)^(1/4) from the mass-weighted second moments", "length"),
        "semi_axis_a_exact": ("ellipse ODE: semi-axis a along x", "length"),
        "semi_axis_error": ("|a - a_exact| relative to R", "1"),
        "semi_axis_error_max": ("max over the run of |a - a_exact|, relative to R", "1"),
        "strain_rate_fit": ("least-squares A of u = A (-x, y)", "rate"),
        "strain_rate_exact": ("ellipse ODE: strain rate A of u = A (-x, y)", "rate"),
        "velocity_error_l1": ("relative L1 velocity error sum |u - u_exact| / sum |u_exact|", "1"),
        "pressure_error_l1": ("relative L1 pressure error sum |p - p_exact| / sum |p_exact|", "1"),
        "kinetic_energy_ratio": ("sum m |u|^2 / sum m |u_exact|^2 at the particles", "1"),
    }
    report_metrics = ("semi_axis_error", "velocity_error_l1", "pressure_error_l1")
    report_scalars = ("final_semi_axis_error", "semi_axis_error_max", "final_velocity_error_l1",
                      "final_pressure_error_l1", "final_kinetic_energy_ratio")
    radius = 1.0
    rho0 = 1.0
    a0 = 1.0  # the strain rate is the time unit

    def validate(self, config):
        if config.resolution * self.radius < 8:
            raise ConfigError(f"--resolution: {config.resolution} gives fewer than 8 particles per radius; use >= 8")

    def _prepare(self, t_end):
        # a fresh trajectory when a later time is asked for (a scored run may end past t_end)
        if getattr(self, "_t_max", -1.0) < t_end:
            self._trajectory = ode.trajectory(t_end, a0_rate=-self.a0, omega=0.0, radius=self.radius)
            self._t_max = t_end

    def exact(self, t, t_end=None):
        """``(a, b, A, P)`` at time t: semi-axes, strain rate of ``u = A (-x, y)`` and centre
        pressure, from the ellipse ODE."""
        self._prepare(max(float(t), t_end or 0.0))
        a, big_a = (float(v) for v in self._trajectory(t))
        b = self.radius**2 / a
        d_big_a = big_a**2 * (b**2 - a**2) / (a**2 + b**2)  # the ODE's right-hand side (Omega = 0)
        pressure = self.rho0 * a**2 * (d_big_a + big_a**2) / 2.0
        return a, b, -big_a, pressure

    def exact_fields(self, pos, t):
        """Exact velocity and pressure at the particle positions ``pos`` at time t."""
        a, b, strain, centre = self.exact(t)
        vel = strain * np.column_stack([-pos[:, 0], pos[:, 1]])
        p = centre * np.clip(1.0 - (pos[:, 0] / a) ** 2 - (pos[:, 1] / b) ** 2, 0.0, None)
        return vel, p

    def exact_positions(self, pos0, t):
        """The exact flow map: a particle at ``pos0`` at t = 0 is at ``(x0 a/R, y0 R/a)``."""
        a, b, _, _ = self.exact(t)
        return np.column_stack([pos0[:, 0] * a / self.radius, pos0[:, 1] * b / self.radius])

    def setup(self, config):
        R = self.radius
        pos, vol, dx = drop_particles(config.resolution, R, config.layout)
        from sphverify.cases.base import perturb

        pos = perturb(pos, dx, config.perturbation, config.seed)
        vel, p = self.exact_fields(pos, 0.0)
        c0 = R * self.a0 / config.mach
        rho = initial_density(p, config, c0, self.rho0)
        a, b, _, _ = self.exact(0.0, config.t_end)
        reach = 1.5 * max(self.exact(config.t_end)[:2]) + 0.5 * R
        return Setup(particles=Particles(pos=pos, vel=vel, rho=rho, volume=vol),
                     box=Box((-reach, -reach), (reach, reach), (False, False)), h=config.hdx * dx, dx=dx,
                     c0=c0, rho0=self.rho0, viscosity_mu=0.0, free_surface=True)

    def particle_metrics(self, pos, vel, mass, p, t) -> dict:
        """The case's metrics of particles at ``pos`` with velocity ``vel``, masses ``mass`` and
        pressure ``p`` at time t (the one formula: ``metrics`` and ``sphverify score``)."""
        a_e, _, strain_e, _ = self.exact(t)
        ue, pe = self.exact_fields(pos, t)
        c = (mass[:, None] * pos).sum(0) / mass.sum()
        x = pos - c
        ixx, iyy = float(np.sum(mass * x[:, 0] ** 2)), float(np.sum(mass * x[:, 1] ** 2))
        a = self.radius * (ixx / iyy) ** 0.25
        strain = float(np.sum(mass * (-vel[:, 0] * x[:, 0] + vel[:, 1] * x[:, 1])) / np.sum(mass * (x**2).sum(1)))
        ke = float(np.sum(mass * (vel**2).sum(1)))
        ke_exact = float(np.sum(mass * (ue**2).sum(1)))
        return {
            "semi_axis_a": a,
            "semi_axis_a_exact": a_e,
            "semi_axis_error": abs(a - a_e) / self.radius,
            "strain_rate_fit": strain,
            "strain_rate_exact": strain_e,
            "velocity_error_l1": relative_l1(vel, ue, ue),
            "pressure_error_l1": float(np.abs(p - pe).sum() / np.abs(pe).sum()),
            "kinetic_energy_ratio": ke / ke_exact,
        }

    def metrics(self, sim, t, config):
        _, _, p = sim.fields(sim.state)
        return self.particle_metrics(sim.state.pos, sim.state.vel, sim.mass, p, t)

    def summary(self, times, series, config):
        return {"semi_axis_error_max": float(np.max(series["semi_axis_error"]))}


def time_to_semi_axis(a, a0=1.0, radius=1.0) -> float:
    """The time the drop takes to shrink its x semi-axis from R to ``a``, by quadrature of the
    energy integral ``A^2 (a^2 + R^4/a^2) = 2 A0^2 R^2`` with ``da/dt = -A a``: an independent
    check of the ODE solution (tests)."""
    from scipy.integrate import quad

    value, _ = quad(lambda s: math.sqrt(s**2 + radius**4 / s**2) / (math.sqrt(2.0) * a0 * radius * s), a, radius,
                    epsabs=1e-14, epsrel=1e-13)
    return value


CASE = EllipticalDrop()
