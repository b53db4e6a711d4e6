"""Work-precision benchmark (``sphverify workprecision``).

``sphverify workprecision --out FILE.nc --figure FILE.png [--quick] [--target-error E]``

Work-precision: for Taylor-Green and the oscillating drop, every scheme at several resolutions
and h/dx (``DEFAULTS``), one run each, threads from the thread policy
(``solver.threads.threads_for``; the numbers do not depend on it). Error = the case's metric
(``ERROR_METRIC``: Taylor-Green ``max_t velocity_error_l1`` over ``[0, 0.08]``, the drop
``semi_axis_error_max`` over ``[0, 2.5]``). Cost, two ways:

- ``pair_interactions`` (the cost the front and the cheapest run are chosen by): right-hand
  side evaluations x (i, j) pairs inside the kernel support at t = 0 x pair-loop passes per
  RHS (2 for the summation-density schemes 1 and 3, 3 for scheme 4bis's Shepard density, one
  more with Antuono diffusion's renormalised gradient). It does not depend on
  the machine, its load or the thread count, so the front it gives is reproducible;
  ``rhs_evaluations`` is recorded beside it.
- ``run_time_s``: wall time of the run loop (stepping and output diagnostics, without the
  solver build and Numba's compilation or cache load), with ``threads`` per run. Timings on
  a shared machine are noisy (a run of the same configuration measured 0.7 to 39.5 s under
  other jobs), so the dataset records the load they were taken under (``loadavg_*``
  attributes: 1-, 5-, 15-minute load averages before and after, and ``busy_cores_of_others``
  sampled before each run); ``on_front_wall_time`` is the front by wall time, for comparison
  only.

The Pareto front of a case is its set of non-dominated runs (no other run is both at most as
expensive and at most as inaccurate, and strictly better in one); the cheapest configuration
for a target error is the run of least cost among those with ``error <= target``. Unstable
runs are recorded (status, failure) but are neither on the front nor candidates.
``--repeats`` takes the minimum wall time of several runs.

Disabled physics (``--physics-cost FILE.nc``): ``sphverify.bench.physics_cost``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time

import numpy as np
import xarray as xr

from solver.physics import SCHEMES
from solver.threads import busy_cores_of_others, threads_for
from sphverify.bench.physics_cost import disabled_physics_cost, load_label, physics_cost_table
from sphverify.cases import builtin_cases, load_case
from sphverify.config import ConfigError, RunConfig
from sphverify.cost import estimate_cost
from sphverify.frontier import pareto_front
from sphverify.io import atomic_savefig, write_dataset
from sphverify.provenance import provenance
from sphverify.report.style import NEUTRAL, legend_outside, series_style
from sphverify.runner import build_simulation, run_case

CLI_NAME = "workprecision"

def _from_cases(attribute: str) -> dict:
    """Each built-in case's declaration of ``attribute`` (the case owns its work-precision metric
    and options; a user case declares the same to take part)."""
    out = {}
    for name in builtin_cases():
        value = getattr(load_case(name), attribute, None)
        if value:
            out[name] = value
    return out


# (metric, "max" over time | "final" | "scalar") and the fixed options, per case
ERROR_METRIC = _from_cases("workprecision_metric")
CASE_OPTIONS = _from_cases("workprecision_options")

DEFAULTS = dict(
    cases=("taylor-green", "oscillating-drop"),
    schemes=tuple(SCHEMES),
    resolutions={"taylor-green": (16, 24, 32, 48), "oscillating-drop": (10, 14, 20)},
    hdxs=(1.3, 1.6, 2.0),
    options=dict(viscosity="mg", integrator="rk4", diffusion="none"),
)
QUICK = dict(
    cases=("taylor-green", "oscillating-drop"),
    schemes=("1", "5"),
    resolutions={"taylor-green": (16, 24), "oscillating-drop": (10,)},
    hdxs=(1.5,),
    options=dict(viscosity="mg", integrator="rk4", diffusion="none"),
    case_options={"taylor-green": dict(t_end=0.05), "oscillating-drop": dict(t_end=0.5)},
)
# default targets: about the error of the mid-range runs (measured, see the report)
DEFAULT_TARGET = {"taylor-green": 0.01, "oscillating-drop": 0.05}


# --------------------------------------------------------------------------------------------
# Cheapest run (the Pareto front: sphverify.frontier)


def cheapest_for_target(cost, error, target):
    """Flat index of the cheapest point with ``error <= target`` (None when there is none)."""
    c = np.asarray(cost, float).ravel()
    e = np.asarray(error, float).ravel()
    ok = np.isfinite(c) & np.isfinite(e) & (e <= target)
    if not ok.any():
        return None
    # least cost; among equal costs the smaller error
    cand = np.flatnonzero(ok)
    order = np.lexsort((e[cand], c[cand]))
    return int(cand[order[0]])


# --------------------------------------------------------------------------------------------
# Work-precision study


# the metric a run of the case uses when the first is absent (a viscous drop is measured
# against the viscous ellipse model, having no exact solution)
ERROR_METRIC_FALLBACK = _from_cases("workprecision_metric_fallback")


def _error_of(ds, case_name):
    name, kind = ERROR_METRIC[case_name]
    if name not in ds:
        name = ERROR_METRIC_FALLBACK.get(case_name, name)
    if name not in ds:
        return math.nan
    v = ds[name].values
    if kind == "scalar":
        return float(v)
    return float(np.max(v)) if kind == "max" else float(v[-1])


def _pairs_at_start(case, cfg):
    """(pair visits of one right-hand side, pair visits of one step's shifting, particles) of the
    run ``cfg`` at t = 0: the load-independent cost of one RHS = pairs inside the kernel support
    x pair-loop passes (the force loop, the density model's kernel sums, the renormalised-
    gradient pre-pass of Antuono diffusion); of the shift, pairs x its passes per step."""
    sim = build_simulation(case, cfg.replace(case, threads=1))
    # pair-loop passes of one right-hand side besides the force loop (the density model's kernel sums)
    passes = 1 + sim.scheme.density.extra_pair_passes
    passes += int(sim.diffusion is not None and bool(getattr(sim.diffusion, "renormalised", False)))
    pairs = sim.count_pairs()
    # shifting: one pass over the pairs per iteration per step (plus, with the Taylor
    # correction, the gradient passes of the carried fields)
    shift_passes = 0
    if sim.shifting is not None:
        shift_passes = sim.shifting.iterations + (len(sim.shift_gradients()) if sim.shifting.correct else 0)
    return pairs * passes, pairs * shift_passes, sim.n


def run_workprecision(cases=DEFAULTS["cases"], schemes=DEFAULTS["schemes"], resolutions=None, hdxs=DEFAULTS["hdxs"],
                      options=None, case_options=None, target_error=None, repeats=1, progress=print) -> xr.Dataset:
    """The work-precision dataset: dims (case, scheme, resolution, hdx) over the union of the
    cases' resolutions (cells a case does not run have status "not_in_study"); per case the
    front mask ``on_front`` and the cheapest run for ``target_error`` (a float for every
    case, or {case: float}; default ``DEFAULT_TARGET``)."""
    cases, schemes, hdxs = tuple(cases), tuple(map(str, schemes)), tuple(float(h) for h in hdxs)
    resolutions = dict(resolutions or DEFAULTS["resolutions"])
    for c in cases:
        if c not in ERROR_METRIC:
            raise ConfigError(f"--cases: {c!r} has no work-precision error metric; one of {', '.join(ERROR_METRIC)}")
        if c not in resolutions:
            raise ConfigError(f"resolutions: none given for case {c!r}")
    bad = [s for s in schemes if s not in SCHEMES]
    if bad:
        raise ConfigError(f"--schemes: {', '.join(bad)} not accepted; one of {', '.join(SCHEMES)}")
    if repeats < 1:
        raise ConfigError(f"--repeats: must be >= 1, got {repeats}")
    options = dict(DEFAULTS["options"] if options is None else options)
    if target_error is None:
        targets = {c: DEFAULT_TARGET.get(c, math.nan) for c in cases}
    elif isinstance(target_error, dict):
        targets = {c: float(target_error.get(c, DEFAULT_TARGET.get(c, math.nan))) for c in cases}
    else:
        targets = {c: float(target_error) for c in cases}
    all_res = sorted({int(r) for c in cases for r in resolutions[c]})
    shape = (len(cases), len(schemes), len(all_res), len(hdxs))
    err = np.full(shape, np.nan)
    run_t = np.full(shape, np.nan)
    pair_work = np.full(shape, np.nan)
    n_rhs = np.full(shape, -1, np.int64)
    n_threads = np.full(shape, -1, np.int64)
    busy_others = np.full(shape, np.nan)
    wall_t = np.full(shape, np.nan)
    n_part = np.full(shape, -1, np.int64)
    n_steps = np.full(shape, -1, np.int64)
    status = np.full(shape, "not_in_study", dtype=object)
    failure = np.full(shape, "", dtype=object)
    configs = {}
    # validate every configuration before running any
    for (a, c), (b, s), (k, hdx) in itertools.product(enumerate(cases), enumerate(schemes), enumerate(hdxs)):
        case = load_case(c)
        for r in resolutions[c]:
            kw = {**CASE_OPTIONS.get(c, {}), **(case_options or {}).get(c, {}), **options,
                  "scheme": s, "resolution": int(r), "hdx": hdx}
            cfg = RunConfig.build(case, **kw)
            # outputs never shrink the step: no more output intervals than whole steps
            dt = estimate_cost(case, cfg).dt
            most = max(1, math.floor(cfg.t_end / dt * (1 + 1e-9))) if math.isfinite(dt) and dt > 0 else cfg.n_outputs
            if most < cfg.n_outputs:
                cfg = cfg.replace(case, n_outputs=most)
            configs[(a, b, all_res.index(int(r)), k)] = (case, cfg)
    load_before = os.getloadavg()
    t_study = time.perf_counter()
    for idx, (case, cfg) in configs.items():
        pairs, shift_pairs, n = _pairs_at_start(case, cfg)
        busy_others[idx] = busy_cores_of_others()
        cfg = cfg.replace(case, threads=threads_for(n))
        best = None
        for _ in range(repeats):
            ds = run_case(case, cfg)
            if best is None or ds.attrs["run_time_s"] < best.attrs["run_time_s"]:
                best = ds
        ds = best
        status[idx] = ds.attrs["status"]
        failure[idx] = ds.attrs["failure"] if ds.attrs["status"] != "ok" else ""
        run_t[idx], wall_t[idx] = ds.attrs["run_time_s"], ds.attrs["wall_time_s"]
        n_rhs[idx], n_threads[idx] = ds.attrs["n_rhs"], ds.attrs["threads"]
        pair_work[idx] = float(ds.attrs["n_rhs"]) * pairs + float(ds.attrs["n_steps"]) * shift_pairs
        n_part[idx], n_steps[idx] = ds.attrs["n_particles"], ds.attrs["n_steps"]
        err[idx] = _error_of(ds, case.name) if ds.attrs["status"] == "ok" else math.nan
        if progress:
            progress(f"{case.name:16s} scheme {cfg.scheme:4s} res {cfg.resolution:3d} hdx {cfg.hdx:3.1f} "
                     f"N {ds.attrs['n_particles']:5d} pairs x RHS {pair_work[idx]:9.3g} run {ds.attrs['run_time_s']:7.3f} s "
                     f"({ds.attrs['threads']} thr) error {err[idx]:.4g} {ds.attrs['status']}")
    load_after = os.getloadavg()
    on_front = np.zeros(shape, np.int8)
    on_front_wall = np.zeros(shape, np.int8)
    cheap = {k: [] for k in ("scheme", "resolution", "hdx", "error", "run_time_s", "pair_interactions")}
    for a, c in enumerate(cases):
        on_front[a] = pareto_front(pair_work[a], err[a]).astype(np.int8)
        on_front_wall[a] = pareto_front(run_t[a], err[a]).astype(np.int8)
        i = cheapest_for_target(pair_work[a], err[a], targets[c])
        if i is None:
            for k, v in (("scheme", ""), ("resolution", -1), ("hdx", math.nan), ("error", math.nan),
                         ("run_time_s", math.nan), ("pair_interactions", math.nan)):
                cheap[k].append(v)
        else:
            b, r, k = np.unravel_index(i, run_t[a].shape)
            cheap["scheme"].append(schemes[b])
            cheap["resolution"].append(all_res[r])
            cheap["hdx"].append(hdxs[k])
            cheap["error"].append(float(err[a][b, r, k]))
            cheap["run_time_s"].append(float(run_t[a][b, r, k]))
            cheap["pair_interactions"].append(float(pair_work[a][b, r, k]))
    dims = ("case", "scheme", "resolution", "hdx")
    ds = xr.Dataset(
        {
            "error": (dims, err, {"long_name": "case error metric (see error_metric)"}),
            "pair_interactions": (dims, pair_work, {"long_name": "RHS evaluations x pairs in the support at t = 0 x "
                                                                 "pair-loop passes per RHS, plus steps x pairs x "
                                                                 "shifting passes per step (load-independent cost; "
                                                                 "the front's cost)"}),
            "rhs_evaluations": (dims, n_rhs),
            "run_time_s": (dims, run_t, {"long_name": "wall time of the run loop (threads: see threads; load: see "
                                                      "loadavg_* and busy_cores_of_others)"}),
            "threads": (dims, n_threads, {"long_name": "Numba threads of the run (thread policy)"}),
            "busy_cores_of_others": (dims, busy_others, {"long_name": "cores used by other processes, sampled "
                                                                      "before the run"}),
            "wall_time_s": (dims, wall_t, {"long_name": "whole run incl. build and cache load"}),
            "n_particles": (dims, n_part),
            "n_steps": (dims, n_steps),
            "status": (dims, status.astype(str)),
            "failure": (dims, failure.astype(str)),
            "on_front": (dims, on_front, {"long_name": "1: on the case's Pareto front (non-dominated) by "
                                                       "pair_interactions"}),
            "on_front_wall_time": (dims, on_front_wall, {"long_name": "1: on the front by run_time_s (load-dependent)"}),
            "error_metric": (("case",), [ERROR_METRIC[c][0] + {"final": " at t_end", "max": " max over time"}.get(ERROR_METRIC[c][1], "")
                                         + (f" (viscous runs: {ERROR_METRIC_FALLBACK[c]})" if c in ERROR_METRIC_FALLBACK else "")
                                         for c in cases]),
            "target_error": (("case",), [targets[c] for c in cases]),
            "cheapest_scheme": (("case",), np.array(cheap["scheme"], dtype=str)),
            "cheapest_resolution": (("case",), np.array(cheap["resolution"], dtype=np.int64)),
            "cheapest_hdx": (("case",), np.array(cheap["hdx"], float)),
            "cheapest_error": (("case",), np.array(cheap["error"], float)),
            "cheapest_run_time_s": (("case",), np.array(cheap["run_time_s"], float)),
            "cheapest_pair_interactions": (("case",), np.array(cheap["pair_interactions"], float)),
        },
        coords={"case": list(cases), "scheme": list(schemes), "resolution": all_res, "hdx": list(hdxs)},
    )
    ds.attrs.update(
        options=json.dumps(options, sort_keys=True),
        case_options=json.dumps({c: {**CASE_OPTIONS.get(c, {}), **(case_options or {}).get(c, {})} for c in cases},
                                sort_keys=True),
        resolutions=json.dumps({c: list(map(int, resolutions[c])) for c in cases}),
        repeats=int(repeats),
        cost="pair_interactions (front, cheapest); run_time_s beside it (min over repeats, load-dependent)",
        loadavg_before=" ".join(f"{x:.2f}" for x in load_before),
        loadavg_after=" ".join(f"{x:.2f}" for x in load_after),
        load_note=load_label(load_before, load_after, busy_others),
        study_time_s=time.perf_counter() - t_study,
        **provenance(int(n_threads.max()) if (n_threads > 0).any() else 1),
    )
    return ds


def front_table(ds: xr.Dataset) -> str:
    lines = [f"cost: pair interactions (RHS evaluations x pairs in the support); wall times under: "
             f"{ds.attrs.get('load_note', 'unrecorded load')}"]
    for c in ds.case.values:
        d = ds.sel(case=c)
        lines.append(f"{c}: error = {str(d.error_metric.values)}; Pareto front (cheapest first):")
        pts = []
        for s, r, h in itertools.product(d.scheme.values, d.resolution.values, d.hdx.values):
            x = d.sel(scheme=s, resolution=r, hdx=h)
            if int(x.on_front):
                pts.append((float(x.pair_interactions), float(x.run_time_s), float(x.error), str(s), int(r), float(h)))
        for w, t, e, s, r, h in sorted(pts):
            lines.append(f"  scheme {s:4s} res {r:3d} hdx {h:3.1f}  {w:9.3g} pair interactions  run {t:7.3f} s  "
                         f"error {e:.4g}")
        if str(d.cheapest_scheme.values):
            lines.append(f"  cheapest with error <= {float(d.target_error):g}: scheme {str(d.cheapest_scheme.values)} "
                         f"res {int(d.cheapest_resolution)} hdx {float(d.cheapest_hdx):g} "
                         f"({float(d.cheapest_pair_interactions):.3g} pair interactions, "
                         f"{float(d.cheapest_run_time_s):.3f} s, error {float(d.cheapest_error):.4g})")
        else:
            lines.append(f"  no run reaches error <= {float(d.target_error):g}")
    return "\n".join(lines)


def plot_workprecision(ds: xr.Dataset, path) -> None:
    """Log-log error against cost per case (columns); colour = scheme, marker = h/dx, marker
    size grows with resolution. Top row: the load-independent cost (pair interactions) with
    the Pareto front as a black line, the cheapest run for the target as a star and the target
    as a dashed line. Bottom row: the same runs against run-loop wall time, labelled with the
    load it was measured under and without a front (a front drawn from timing noise misleads)."""
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt
    import matplotlib.ticker


    cases = list(ds.case.values)
    fig, axes = plt.subplots(2, len(cases), figsize=(5.2 * len(cases) + 2.0, 8.2), squeeze=False,
                             constrained_layout=True)
    markers = ["o", "s", "^", "D", "v", "P"]
    for col, c in enumerate(cases):
        d = ds.sel(case=c)
        res_vals = [int(r) for r in d.resolution.values if (d.sel(resolution=r).status != "not_in_study").any()]
        for row, cost in enumerate(("pair_interactions", "run_time_s")):
            ax = axes[row, col]
            for b, s in enumerate(d.scheme.values):
                for k, h in enumerate(d.hdx.values):
                    x = d.sel(scheme=s, hdx=h)
                    t, e = x[cost].values, x.error.values
                    sizes = [12 + 40 * (res_vals.index(int(r)) / max(1, len(res_vals) - 1)) if int(r) in res_vals else 0
                             for r in x.resolution.values]
                    ok = np.isfinite(t) & np.isfinite(e) & (e > 0)
                    ax.scatter(t[ok], e[ok], s=np.asarray(sizes)[ok], color=series_style(f"scheme {s}", group="scheme")["color"],
                               marker=markers[k % len(markers)], alpha=0.8, label=f"scheme {s}" if k == 0 else None,
                               edgecolors="none")
            target = float(d.target_error)
            if math.isfinite(target):
                ax.axhline(target, color="0.4", ls="--", lw=0.8, label=f"target {target:g}")
            if row == 0:
                f = d.on_front.values.astype(bool)
                ft, fe = d[cost].values[f], d.error.values[f]
                order = np.argsort(ft)
                if ft.size >= 2:  # a front of one run is a circle, not a line the legend would promise
                    ax.step(ft[order], fe[order], where="post", color=NEUTRAL, lw=1.2, label="Pareto front")
                ax.scatter(ft, fe, s=70, facecolors="none", edgecolors=NEUTRAL, linewidths=1.0,
                           label="on the front" if ft.size >= 2 else "Pareto front: one run")
                if math.isfinite(float(d.cheapest_pair_interactions)):
                    ax.scatter([float(d.cheapest_pair_interactions)], [float(d.cheapest_error)], marker="*", s=220,
                               color="gold", edgecolors="k", zorder=5,
                               label=f"cheapest: {str(d.cheapest_scheme.values)}, res {int(d.cheapest_resolution)}, "
                                     f"h/dx {float(d.cheapest_hdx):g}")
                ax.set_xlabel("cost: RHS evaluations x pairs in the support (load-independent)")
                ax.set_title(f"{c}  (markers: h/dx " + ", ".join(f"{markers[k]}={h:g}" for k, h in enumerate(d.hdx.values))
                             + "; size: resolution)", fontsize=8)
            else:
                thr = sorted({int(v) for v in d.threads.values.ravel() if v > 0}) if "threads" in d else []
                ax.set_xlabel("run-loop wall time [s]" + (f" ({'/'.join(map(str, thr))} thread(s))" if thr else ""))
                import textwrap

                ax.set_title("same runs by wall time (no front: timings depend on the load)\n"
                             + textwrap.fill(str(ds.attrs.get("load_note", "load not recorded")), 75), fontsize=7)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_ylabel(str(d.error_metric.values))
            ax.grid(True, which="both", alpha=0.3)
            if col == len(cases) - 1:  # one legend per row, outside the data
                legend_outside(ax, fontsize=6.5)
    path = Path(path)
    atomic_savefig(fig, path, dpi=130)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# CLI


def cli_main(argv: list[str]) -> int:
    """``sphverify workprecision --out FILE.nc --figure FILE.png [--quick] [--target-error E]
    [--physics-cost FILE.nc]``."""
    p = argparse.ArgumentParser(prog="sphverify workprecision",
                                description="Error against run time for every scheme; Pareto front; cost of disabled physics.")
    p.add_argument("--out", help="work-precision netCDF file (written atomically)")
    p.add_argument("--figure", help="work-precision PNG (log-log error vs run time, Pareto front)")
    p.add_argument("--quick", action="store_true", help="schemes 1 and 5, two TG resolutions, one drop resolution, short runs")
    p.add_argument("--target-error", type=float, default=None,
                   help="target error for the cheapest configuration (default per case: "
                        + ", ".join(f"{c} {v:g}" for c, v in DEFAULT_TARGET.items()) + ")")
    p.add_argument("--cases", nargs="+", default=None)
    p.add_argument("--schemes", nargs="+", default=None)
    p.add_argument("--hdx", type=float, nargs="+", default=None)
    p.add_argument("--repeats", type=int, default=1, help="runs per configuration; the cost is the minimum")
    p.add_argument("--physics-cost", metavar="FILE.nc", help="also measure the cost of disabled physics, write it here")
    p.add_argument("--only-physics-cost", action="store_true", help="skip the work-precision study")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.only_physics_cost and not a.physics_cost:
        raise ConfigError("--only-physics-cost: give --physics-cost FILE.nc")
    if not a.only_physics_cost and not a.out:
        raise ConfigError("--out: required (the work-precision dataset)")
    if a.target_error is not None and not (a.target_error > 0 and math.isfinite(a.target_error)):
        raise ConfigError(f"--target-error: must be finite and > 0, got {a.target_error}")
    progress = None if a.quiet else print
    if not a.only_physics_cost:
        spec = dict(QUICK if a.quick else DEFAULTS)
        kw = dict(cases=spec["cases"], schemes=spec["schemes"], resolutions=spec["resolutions"], hdxs=spec["hdxs"],
                  options=spec["options"], case_options=spec.get("case_options"))
        if a.cases:
            kw["cases"] = a.cases
        if a.schemes:
            kw["schemes"] = a.schemes
        if a.hdx:
            kw["hdxs"] = a.hdx
        ds = run_workprecision(**kw, target_error=a.target_error, repeats=a.repeats, progress=progress)
        write_dataset(ds, a.out)
        if a.figure:
            plot_workprecision(ds, a.figure)
        print(front_table(ds))
        print(f"written {a.out}" + (f" and {a.figure}" if a.figure else "") + f" ({ds.attrs['study_time_s']:.0f} s)")
    if a.physics_cost:
        pc = disabled_physics_cost(resolution=40 if a.quick else 100, progress=progress,
                                   repeats=3 if a.quick else 31, sample_s=0.05)
        write_dataset(pc, a.physics_cost)
        print(physics_cost_table(pc))
        print(f"written {a.physics_cost}")
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
