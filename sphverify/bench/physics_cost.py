"""The cost of disabled physics (``sphverify workprecision --physics-cost FILE.nc``,
``disabled_physics_cost``): the median time of one right-hand side ``sim.derivatives(sim.state)`` (threads = 1) of Taylor-Green at
resolution 100, h/dx 1.3, scheme 5, for the configurations full (MG + Antuono), no viscosity,
no diffusion, neither. Each configuration is built the cheapest way (the term compiled out,
``viscosity=None`` / ``diffusion=None``) and the naive way (the term compiled in with a zero
coefficient: MG with mu = 0, Antuono with delta = 0); "neither" also by a minimal loop
(``minimal_loop``, generated from ``solver.minimal_template``: only the scheme-5 pressure
gradient and continuity terms, the same neighbour loop, pair functions and parallel structure
as the template, checked to give the same numbers; labelled "hand-stripped" in the dataset),
and the same with the kernel function's redundant ``q < 2`` test put back
(``minimal_loop(kernel_guard=True)``), which tells the kernel's own guard apart from any cost
of compiled-out physics. The wall cost: the hydrostatic column (mirror-ghost
bottom wall, gravity) against a periodic Taylor-Green box with the same number of fluid
particles, both scheme 5 without viscosity or diffusion. Reported: ns per pair (RHS time /
pairs inside the support, ghosts included) and the ratio to the cheapest build of the same
configuration, for the whole RHS and for the compiled pair loop alone. Builds are timed
round-robin (31 samples of ~0.05 s, one sample of each build in turn) so that load changes of
the shared machine affect all of them alike; ratios from the medians (``ratio``) and from
the fastest samples (``ratio_of_min``, less sensitive to other jobs).
"""
from __future__ import annotations

import os
import time

import numpy as np
import xarray as xr

from solver.kernels import wendland_c2_dshape_over_q, wendland_c2_dshape_over_q_within_support
from solver.specialise import specialise
from solver.threads import busy_cores_of_others
from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.provenance import provenance
from sphverify.runner import build_simulation


def load_label(before, after, busy=None) -> str:
    """What the wall times were measured under, e.g. "load average 1.02 -> 1.85 (1 min);
    other processes used 0.0-1.1 cores before the runs; 2 cores"."""
    from solver.threads import available_cores

    text = f"load average {before[0]:.2f} -> {after[0]:.2f} (1 min)"
    b = np.asarray(busy if busy is not None else [], float)
    b = b[np.isfinite(b)]
    if b.size:
        text += f"; other processes used {b.min():.1f}-{b.max():.1f} cores before the runs"
    return text + f"; {available_cores()} cores"


def minimal_loop(kernel_guard: bool = False):
    """The benchmark's control loop, generated from ``solver.minimal_template`` (the scheme-5
    pair loop without the viscous and diffusive accumulators, the power outputs and the
    compile-time switches; the same neighbour loop and pair functions as
    ``rhs_template.pair_forces``), with the Wendland C2 derivative without or (``kernel_guard``)
    with its redundant ``q >= 2`` test."""
    d = wendland_c2_dshape_over_q if kernel_guard else wendland_c2_dshape_over_q_within_support
    return specialise("solver.minimal_template", {"kernel_dshape_over_q": d}).minimal_pair_forces


def minimal_scheme5_pair_forces(*args):
    """``minimal_loop()`` on the arguments of ``_minimal_args``."""
    return minimal_loop(False)(*args)


def minimal_scheme5_pair_forces_kernel_guard(*args):
    """``minimal_loop(kernel_guard=True)``: separates the kernel's own guard from any cost of
    compiled-out physics."""
    return minimal_loop(True)(*args)


def _minimal_args(sim):
    """Arguments of the minimal loop for the current state of ``sim`` (a periodic scheme-5
    Wendland-C2 simulation without walls); the outputs ``acc``, ``dq`` last."""
    y = sim.state
    rho, vol, p = sim.fields(y)
    n = sim.n
    return (y.pos, y.vel, rho, vol, sim.mass, p, sim.nbr, sim.count, sim.lengths, sim.par, n, np.empty((n, 2)),
            np.empty(n))


def minimal_derivatives(sim, loop=None):
    """A right-hand side like ``sim.derivatives`` for scheme 5 without viscosity, diffusion,
    body force or walls, with the minimal loop: the same field work (rho = q, V = m / rho, p
    from the EOS), then the loop."""
    from solver.integrators import Derivatives

    y = sim.state
    rho = y.q
    vol = sim.mass / rho
    n = sim.n
    p = np.empty(n)
    sim.rhs.pressures(rho, sim.eos.rho0, sim.eos.c0, sim.eos.background_pressure, n, p)
    acc = np.empty((n, 2))
    dq = np.empty(n)
    (loop or minimal_loop())(y.pos, y.vel, rho, vol, sim.mass, p, sim.nbr, sim.count, sim.lengths, sim.par, n, acc,
                             dq)
    return Derivatives(acc, dq, 0.0, 0.0)


def _template_loop_call(sim):
    """A closure calling the build's compiled pair loop alone on the current state."""
    inputs = sim.pair_inputs(sim.state)
    n = sim.n
    acc, dq, pv, pd = np.empty((n, 2)), np.empty(n), np.zeros(n), np.zeros(n)

    def call():
        sim.rhs.pair_forces(*inputs, sim.nbr, sim.count, sim.lengths, sim.par, n, acc, dq, pv, pd, sim._grad_rho)
        return acc, dq

    return call


def _taylor_green_sim(resolution, hdx, viscosity_mu=None, diffusion_delta=None):
    """Periodic Taylor-Green, scheme 5, one thread; ``viscosity_mu`` None = no viscous term
    (compiled out), a float = MG with that mu (0 = compiled in, zero coefficient); likewise
    ``diffusion_delta`` for Antuono's diffusion."""
    from solver import AntuonoDiffusion, LinearEOS, MonaghanGingoldViscosity, Simulation, WendlandC2
    case = load_case("taylor-green")
    cfg = RunConfig.build(case, scheme="5", viscosity="none", diffusion="none", resolution=resolution, hdx=hdx,
                          threads=1, background_pressure=1.0)
    setup = case.setup(cfg)
    eos = LinearEOS(c0=setup.c0, rho0=setup.rho0, background_pressure=1.0)
    return Simulation(particles=setup.particles, box=setup.box, h=setup.h, scheme="5", kernel=WendlandC2(), eos=eos,
                      viscosity=None if viscosity_mu is None else MonaghanGingoldViscosity(mu=viscosity_mu),
                      diffusion=None if diffusion_delta is None else AntuonoDiffusion(delta=diffusion_delta),
                      threads=1)


def _hydrostatic_sim(resolution, hdx):
    case = load_case("hydrostatic")
    cfg = RunConfig.build(case, scheme="5", viscosity="none", diffusion="none", resolution=resolution, hdx=hdx,
                          threads=1)
    return build_simulation(case, cfg)


def _round_robin_medians(calls: dict, repeats: int, sample_s: float):
    """Median and min seconds per call of each callable, sampled in turn ``repeats`` times
    (each sample ``~sample_s`` seconds of calls, calibrated after a warm-up call)."""
    n_calls = {}
    for k, f in calls.items():
        f()
        t0 = time.perf_counter()
        f()
        one = max(time.perf_counter() - t0, 1e-6)
        n_calls[k] = max(1, int(sample_s / one))
    samples = {k: [] for k in calls}
    for _ in range(repeats):
        for k, f in calls.items():
            m = n_calls[k]
            t0 = time.perf_counter()
            for _ in range(m):
                f()
            samples[k].append((time.perf_counter() - t0) / m)
    return ({k: float(np.median(v)) for k, v in samples.items()}, {k: float(np.min(v)) for k, v in samples.items()})


# (configuration, build, kind): kind "sim" = a Simulation's derivatives, "minimal" = hand-stripped
PHYSICS_BUILDS = (
    ("full", "MG + Antuono", dict(viscosity_mu="case", diffusion_delta=0.1)),
    ("no viscosity", "compiled out (viscosity=None) + Antuono", dict(viscosity_mu=None, diffusion_delta=0.1)),
    ("no viscosity", "MG with mu = 0 + Antuono", dict(viscosity_mu=0.0, diffusion_delta=0.1)),
    ("no diffusion", "MG + compiled out (diffusion=None)", dict(viscosity_mu="case", diffusion_delta=None)),
    ("no diffusion", "MG + Antuono with delta = 0", dict(viscosity_mu="case", diffusion_delta=0.0)),
    ("neither", "both compiled out", dict(viscosity_mu=None, diffusion_delta=None)),
    ("neither", "MG mu = 0 + Antuono delta = 0", dict(viscosity_mu=0.0, diffusion_delta=0.0)),
    ("neither", "hand-stripped minimal loop", "minimal"),
    ("neither", "hand-stripped + the kernel's q < 2 test", "minimal-guard"),
    ("walls", "periodic Taylor-Green (no walls)", "periodic"),
    ("walls", "hydrostatic column (bottom mirror wall, gravity)", "hydrostatic"),
)


def disabled_physics_cost(resolution=100, hdx=1.3, repeats=31, sample_s=0.05, progress=print) -> xr.Dataset:
    """The cost table of the module docstring as a dataset (dim ``build``): ``rhs_s``
    (median seconds of one ``derivatives``), ``rhs_min_s``, ``loop_s`` (the compiled pair
    loop alone), ``pairs``, ``ns_per_pair`` (RHS), ``loop_ns_per_pair``, ``ratio`` (RHS time
    over the cheapest build of the same configuration), ``loop_ratio``, the same from the
    fastest samples (``ratio_of_min``, ``loop_ratio_of_min``);
    ``max_rel_diff_minimal_vs_compiled_out`` compares the hand-stripped loops' acc and drho
    with the compiled-out build's (relative to their max)."""
    load_before = os.getloadavg()
    mu_case = 1.0 / 100.0  # Taylor-Green's default Re = 100: mu = rho0 U L / Re
    sims = {}
    minimal_kinds = {"minimal": minimal_loop(), "minimal-guard": minimal_loop(kernel_guard=True)}
    for k, (conf, label, spec) in enumerate(PHYSICS_BUILDS):
        if isinstance(spec, str) and spec in minimal_kinds:
            continue
        if spec == "periodic":
            sims[k] = _taylor_green_sim(resolution, hdx)
        elif spec == "hydrostatic":
            sims[k] = _hydrostatic_sim(resolution, hdx)
        else:
            mu = mu_case if spec["viscosity_mu"] == "case" else spec["viscosity_mu"]
            sims[k] = _taylor_green_sim(resolution, hdx, mu, spec["diffusion_delta"])
    k_out = next(k for k, b in enumerate(PHYSICS_BUILDS) if b[0] == "neither" and b[1] == "both compiled out")
    base = sims[k_out]
    # the hand-stripped loops must compute the same thing
    a_ref, d_ref = _template_loop_call(base)()
    a_ref, d_ref = a_ref.copy(), d_ref.copy()
    max_diff = 0.0
    rhs_calls, loop_calls = {}, {}
    for k, (conf, label, spec) in enumerate(PHYSICS_BUILDS):
        if isinstance(spec, str) and spec in minimal_kinds:
            loop = minimal_kinds[spec]
            args = _minimal_args(base)
            loop(*args)
            max_diff = max(max_diff, float(np.max(np.abs(args[-2] - a_ref))) / max(float(np.max(np.abs(a_ref))), 1e-300),
                           float(np.max(np.abs(args[-1] - d_ref))) / max(float(np.max(np.abs(d_ref))), 1e-300))
            rhs_calls[k] = (lambda loop=loop: minimal_derivatives(base, loop))
            loop_calls[k] = (lambda loop=loop, args=args: loop(*args))
        else:
            s = sims[k]
            rhs_calls[k] = (lambda s=s: s.derivatives(s.state))
            loop_calls[k] = _template_loop_call(s)
    if progress:
        progress(f"timing {len(rhs_calls)} builds, {repeats} round-robin samples of ~{sample_s:g} s each ...")
    rhs_med, rhs_min = _round_robin_medians(rhs_calls, repeats, sample_s)
    loop_med, loop_min = _round_robin_medians(loop_calls, repeats, sample_s)
    pairs = {k: (sims[k].count_pairs() if k in sims else base.count_pairs()) for k in range(len(PHYSICS_BUILDS))}
    n_fluid = {k: (sims[k].n if k in sims else base.n) for k in range(len(PHYSICS_BUILDS))}
    confs = [b[0] for b in PHYSICS_BUILDS]

    def ratios(t):
        out = []
        for k, conf in enumerate(confs):
            group = [j for j, c in enumerate(confs) if c == conf]
            if conf == "walls":  # the periodic box is the reference, per pair
                ref = next(j for j in group if PHYSICS_BUILDS[j][2] == "periodic")
                out.append(t[k] / pairs[k] / (t[ref] / pairs[ref]))
            else:
                out.append(t[k] / min(t[j] for j in group))
        return out

    ratio, loop_ratio = ratios(rhs_med), ratios(loop_med)
    ratio_min, loop_ratio_min = ratios(rhs_min), ratios(loop_min)
    nb = len(PHYSICS_BUILDS)
    ds = xr.Dataset(
        {
            "configuration": (("build",), confs),
            "build_label": (("build",), [b[1] for b in PHYSICS_BUILDS]),
            "rhs_s": (("build",), [rhs_med[k] for k in range(nb)], {"long_name": "median s per derivatives()"}),
            "rhs_min_s": (("build",), [rhs_min[k] for k in range(nb)]),
            "loop_s": (("build",), [loop_med[k] for k in range(nb)], {"long_name": "median s per pair loop alone"}),
            "pairs": (("build",), [pairs[k] for k in range(nb)]),
            "n_fluid": (("build",), [n_fluid[k] for k in range(nb)]),
            "ns_per_pair": (("build",), [rhs_med[k] / pairs[k] * 1e9 for k in range(nb)]),
            "loop_ns_per_pair": (("build",), [loop_med[k] / pairs[k] * 1e9 for k in range(nb)]),
            "ratio": (("build",), ratio, {"long_name": "RHS time / cheapest build of the configuration "
                                                       "(walls: per pair, over the periodic box)"}),
            "loop_ratio": (("build",), loop_ratio),
            "loop_min_s": (("build",), [loop_min[k] for k in range(nb)]),
            "ratio_of_min": (("build",), ratio_min, {"long_name": "as ratio, from the fastest samples (load-robust)"}),
            "loop_ratio_of_min": (("build",), loop_ratio_min),
        },
        coords={"build": np.arange(nb)},
    )
    ds["max_rel_diff_minimal_vs_compiled_out"] = max_diff
    k_per = next(k for k, b in enumerate(PHYSICS_BUILDS) if b[2] == "periodic")
    k_hyd = next(k for k, b in enumerate(PHYSICS_BUILDS) if b[2] == "hydrostatic")
    ds["rhs_time_ratio_walls"] = rhs_med[k_hyd] / rhs_med[k_per]
    ds.attrs.update(case="taylor-green (walls: hydrostatic)", resolution=int(resolution), hdx=float(hdx), scheme="5",
                    repeats=int(repeats), statistic="median of round-robin samples",
                    load_note=load_label(load_before, os.getloadavg(), [busy_cores_of_others()]), **provenance(1))
    return ds


def physics_cost_table(ds: xr.Dataset) -> str:
    lines = [f"timed under: {ds.attrs.get('load_note', 'unrecorded load')}"]
    lines += [f"{'configuration':13s} {'build':48s} {'N':>6s} {'pairs':>7s} {'RHS ms':>7s} {'ns/pair':>7s} "
             f"{'ratio':>6s} {'(min)':>6s} {'loop ns/pair':>12s} {'loop ratio':>10s} {'(min)':>6s}"]
    for k in ds.build.values:
        x = ds.sel(build=k)
        lines.append(f"{str(x.configuration.values):13s} {str(x.build_label.values):48s} {int(x.n_fluid):6d} "
                     f"{int(x.pairs):7d} {float(x.rhs_s) * 1e3:7.3f} {float(x.ns_per_pair):7.2f} {float(x.ratio):6.3f} "
                     f"{float(x.ratio_of_min):6.3f} {float(x.loop_ns_per_pair):12.2f} {float(x.loop_ratio):10.3f} "
                     f"{float(x.loop_ratio_of_min):6.3f}")
    lines.append("ratio: median times; (min): fastest samples; walls rows: per pair, over the periodic box")
    lines.append(f"hand-stripped loops vs compiled-out build: max relative difference of acc, drho "
                 f"{float(ds.max_rel_diff_minimal_vs_compiled_out):.2g}")
    lines.append(f"walls: hydrostatic RHS / periodic RHS (same fluid particle count) = {float(ds.rhs_time_ratio_walls):.3f}")
    return "\n".join(lines)


