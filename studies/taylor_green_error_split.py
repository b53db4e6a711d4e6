"""Where the Taylor-Green velocity error lives (docs/corrected_scheme.md, "Error split").

Runs one Taylor-Green configuration and prints, at every output time, the L1 velocity error
split into the amplitude (decay-rate) error and the shape residual:

    a      = sum m u . phi / sum m phi . phi     (phi the exact mode shape at the particles)
    amp    = a / exp(b t) - 1                     (wrong decay rate: the viscous operator, ...)
    shape  = sum |u - a phi| / sum |u_exact|      (particle disorder, acoustic noise)

and the pressure's projection on the exact pressure mode (``p_amp``, relative) with the RMS of
the rest relative to max |p_exact| (``p_noise``, the acoustic noise), and the largest IPST
displacement the current set would get (``dr_max``, units of dx: the set's non-uniformity).
At the end: steps, time-loop cost per step, linear and angular momentum, energy residual.

    .venv/bin/python studies/taylor_green_error_split.py resolution=50 t_end=2 \\
        diffusion=antuono laplacian_order=4

Any run option or case parameter as ``name=value``; the defaults are the corrected scheme of
the studies (quintic spline, h/dx 1.2, RK4 CFL 0.5, IPST), t_end 2, 10 outputs, one thread.
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np

from sphverify.cases import load_case
from sphverify.config import RUN_OPTION_BY_NAME, RunConfig
from sphverify.runner import build_simulation

DEFAULTS = dict(scheme="corrected", viscosity="corrected", shifting="ipst", kernel="quintic-spline", hdx=1.2,
                cfl=0.5, t_end=2.0, n_outputs=10, threads=1, resolution=50)


def parse(argv):
    values = dict(DEFAULTS)
    for arg in argv:
        name, _, value = arg.partition("=")
        values[name.replace("-", "_")] = value
    case = load_case("taylor-green")
    params = {o.name: o for o in case.parameters}
    checked = {k: (RUN_OPTION_BY_NAME.get(k) or params[k]).check(v) for k, v in values.items()}
    return case, RunConfig.build(case, **checked)


def split(case, sim, t, re):
    pos, vel, m = sim.state.pos, sim.state.vel, sim.mass
    exact = case.exact_velocity(pos, t, re)
    ae = math.exp(case.decay_rate(re) * t)
    phi = exact / ae
    a = float(np.sum(m * np.einsum("ij,ij->i", vel, phi)) / np.sum(m * np.einsum("ij,ij->i", phi, phi)))
    den = np.hypot(*exact.T).sum()
    p = sim.fields(sim.state)[2]
    pe = case.exact_pressure(pos, t, re)
    pn, pe = p - p.mean(), pe - pe.mean()
    bp = float(np.sum(pn * pe) / np.sum(pe * pe))
    noise = float(np.sqrt(np.mean((pn - bp * pe) ** 2)) / np.abs(pe).max()) if t > 0 else 0.0
    shift = sim.surface_terms()[2]
    return dict(t=t, l1=float(np.hypot(*(vel - exact).T).sum() / den), amp=a / ae - 1.0,
                shape=float(np.hypot(*(vel - a * phi).T).sum() / den), p_amp=bp - 1.0, p_noise=noise,
                dr_max=float(0.1 * sim.h**2 * np.hypot(*shift.T).max() / sim.dx))


def main(argv):
    case, cfg = parse(argv)
    sim = build_simulation(case, cfg)
    print("# " + " ".join(f"{k}={v}" for k, v in sorted(cfg.options.items()) if v is not None)
          + " " + " ".join(f"{k}={v}" for k, v in cfg.case_params.items()))
    print(f"{'t':>6} {'L1':>9} {'amp':>9} {'shape':>9} {'p_amp':>8} {'p_noise':>8} {'dr_max':>9}")

    def observer(s):
        r = split(case, s, s.time, cfg.re)
        print(f"{r['t']:6.3f} {r['l1']:9.5f} {r['amp']:+9.5f} {r['shape']:9.5f} {r['p_amp']:+8.4f} "
              f"{r['p_noise']:8.4f} {r['dr_max']:9.2e}", flush=True)
        return {}

    t0 = time.perf_counter()
    _, records = sim.run(cfg.t_end, n_outputs=cfg.n_outputs, observer=observer)
    wall = time.perf_counter() - t0

    def total(r):
        return sum(r[k] for k in ("kinetic_energy", "internal_energy", "potential_energy",
                                  "viscous_dissipated_energy", "diffusion_dissipated_energy"))

    last = records[-1]
    iters = getattr(sim, "shift_iterations_total", 0) / max(sim.step_count, 1)
    print(f"# steps {sim.step_count}, time loop {wall:.1f} s, {1000 * wall / sim.step_count:.1f} ms/step "
          f"(includes the outputs), shift iterations/step {iters:.2f}")
    print(f"# sum m u = ({last['linear_momentum_x']:.2e}, {last['linear_momentum_y']:.2e}), "
          f"angular momentum {last['angular_momentum']:.2e}, energy residual {total(last) - total(records[0]):.2e} "
          f"(E_k(0) = {records[0]['kinetic_energy']:.3f})")


if __name__ == "__main__":
    main(sys.argv[1:])
