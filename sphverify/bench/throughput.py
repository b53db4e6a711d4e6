"""Solver benchmark (``make bench``): cost per neighbour pair and particle-steps per second.

For Taylor-Green at several resolutions and h/dx, scheme 5 + MG, with 1 and 2 threads:
- ``ns_per_pair``: wall time of one right-hand side divided by the number of (i, j) pairs
  inside the kernel support (each ordered pair counted once, as the gather loop visits it);
  ``ns_per_pair_per_core`` multiplies by the thread count;
- ``particle_steps_per_s``: particles x RK4 steps per second of wall time, including the
  neighbour-list upkeep and the integrator's array work;
- medians over ``--repeats`` timings, so one noisy sample does not decide;
- ``cached_start_s``: a fresh process building the solver and evaluating one right-hand side
  with a warm Numba cache (the cost a user pays per run);
- the load the timings were taken under (``loadavg_before``/``loadavg_after``, ``load_note``:
  1-minute load average and the cores other processes used at the start), since on a shared
  machine a second thread can cost 10x instead of saving 1.7x.
Writes an xarray dataset and prints a table. ``--crossover FILE.nc`` instead measures the
thread crossover behind ``solver.threads`` (``thread_crossover``).
"""
from __future__ import annotations

import argparse
import itertools
import subprocess
import sys
import time

import numba
import numpy as np
import xarray as xr

from sphverify.cases import load_case
from sphverify.config import ConfigError, RunConfig
from sphverify.io import check_output, write_dataset
from sphverify.provenance import provenance
from sphverify.runner import build_simulation


def _sim(resolution, hdx, threads, scheme="5", viscosity="mg", diffusion="none", integrator="rk4"):
    case = load_case("taylor-green")
    cfg = RunConfig.build(case, scheme=scheme, viscosity=viscosity, diffusion=diffusion, resolution=resolution,
                          hdx=hdx, threads=threads, background_pressure=1.0, integrator=integrator)
    return build_simulation(case, cfg)


def time_rhs(sim, repeats):
    """Median wall time of one right-hand side (after a warm-up call)."""
    sim.derivatives(sim.state)
    samples = []
    n_calls = max(1, int(2e6 // max(sim.n, 1)))  # ~0.1-1 s per sample
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_calls):
            sim.derivatives(sim.state)
        samples.append((time.perf_counter() - t0) / n_calls)
    return float(np.median(samples))


def time_steps(sim, repeats, steps=None):
    """Median wall time of one full time step (integrator + neighbour upkeep)."""
    sim.step()
    steps = steps or max(2, int(4e5 // max(sim.n, 1)))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step()
        samples.append((time.perf_counter() - t0) / steps)
    return float(np.median(samples))


def cached_start_seconds():
    """Wall time of a new process that builds a solver and evaluates one RHS (warm cache)."""
    code = ("import time; t=time.perf_counter();"
            "from sphverify.bench.throughput import _sim; s=_sim(50, 1.5, 1); s.derivatives(s.state);"
            "print(time.perf_counter()-t)")
    out = []
    for _ in range(2):  # the first may compile into the cache; the second is the measurement
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        out.append(float(r.stdout.strip().splitlines()[-1]))
    return out[-1]


def thread_crossover(resolutions=(16, 24, 32, 48, 64, 71, 100, 141, 200), hdx=1.5, threads=(1, 2), repeats=7,
                     sample_s=0.3, progress=print):
    """Wall time of one RK4 step of Taylor-Green (scheme 5 + MG, h/dx ``hdx``) per particle
    count and thread count: the measurement behind ``solver.threads``. The thread counts are
    timed round-robin (one sample of each in turn, ~``sample_s`` each) on one simulation, so a
    change of the machine's load hits all of them alike; medians and minima over ``repeats``.
    Returns a dataset (dims resolution, threads) with ``step_s_median``, ``step_s_min``,
    ``n_particles`` and the load average it was taken under."""
    import os

    threads = tuple(t for t in threads if t <= numba.config.NUMBA_NUM_THREADS)
    med = np.full((len(resolutions), len(threads)), np.nan)
    low = np.full_like(med, np.nan)
    n_part = np.zeros(len(resolutions), np.int64)
    load_before = os.getloadavg()
    for a, res in enumerate(resolutions):
        sim = _sim(res, hdx, 1)
        n_part[a] = sim.n
        samples = {t: [] for t in threads}
        one = 1e-6
        for t in threads:  # warm-up: compile/wake each pool size once, size the samples
            numba.set_num_threads(t)
            sim.step()
            t0 = time.perf_counter()
            sim.step()
            one = max(one, time.perf_counter() - t0)
        steps = max(2, int(sample_s / one))
        for _ in range(repeats):
            for t in threads:
                numba.set_num_threads(t)
                t0 = time.perf_counter()
                for _ in range(steps):
                    sim.step()
                samples[t].append((time.perf_counter() - t0) / steps)
        numba.set_num_threads(1)
        for c, t in enumerate(threads):
            med[a, c], low[a, c] = np.median(samples[t]), np.min(samples[t])
        if progress:
            progress(f"res {res:4d} N {sim.n:6d}  " + "  ".join(
                f"{t} thr {med[a, c] * 1e3:8.3f} ms (min {low[a, c] * 1e3:8.3f})" for c, t in enumerate(threads))
                + (f"  speed-up {med[a, 0] / med[a, -1]:.2f}x" if len(threads) > 1 else ""))
    ds = xr.Dataset({"step_s_median": (("resolution", "threads"), med),
                     "step_s_min": (("resolution", "threads"), low),
                     "n_particles": (("resolution",), n_part)},
                    coords={"resolution": list(resolutions), "threads": list(threads)})
    ds.attrs.update(case="taylor-green", scheme="5", viscosity="mg", integrator="rk4", hdx=float(hdx),
                    repeats=repeats, loadavg_before=" ".join(f"{x:.2f}" for x in load_before),
                    loadavg_after=" ".join(f"{x:.2f}" for x in os.getloadavg()), **provenance(max(threads)))
    return ds


def run_benchmark(resolutions=(100, 200), hdxs=(1.3, 2.0), threads=(1, 2), repeats=5):
    threads = tuple(t for t in threads if t <= numba.config.NUMBA_NUM_THREADS)
    shape = (len(resolutions), len(hdxs), len(threads))
    out = {k: np.full(shape, np.nan) for k in ("ns_per_pair", "ns_per_pair_per_core", "rhs_s", "step_s",
                                               "particle_steps_per_s", "pairs", "n_particles")}
    import os

    from solver.threads import busy_cores_of_others

    load_before, busy = os.getloadavg(), busy_cores_of_others()
    for (a, res), (b, hdx), (c, nt) in itertools.product(enumerate(resolutions), enumerate(hdxs), enumerate(threads)):
        sim = _sim(res, hdx, nt)
        pairs = sim.count_pairs()
        rhs = time_rhs(sim, repeats)
        step = time_steps(sim, repeats)
        out["pairs"][a, b, c] = pairs
        out["n_particles"][a, b, c] = sim.n
        out["rhs_s"][a, b, c] = rhs
        out["ns_per_pair"][a, b, c] = rhs / pairs * 1e9
        out["ns_per_pair_per_core"][a, b, c] = rhs / pairs * 1e9 * nt
        out["step_s"][a, b, c] = step
        out["particle_steps_per_s"][a, b, c] = sim.n / step
    dims = ("resolution", "hdx", "threads")
    ds = xr.Dataset({k: (dims, v) for k, v in out.items()},
                    coords={"resolution": list(resolutions), "hdx": list(hdxs), "threads": list(threads)})
    ds["cached_start_s"] = cached_start_seconds()
    load_after = os.getloadavg()
    ds.attrs.update(case="taylor-green", scheme="5", viscosity="mg", integrator="rk4", repeats=repeats,
                    statistic="median", loadavg_before=" ".join(f"{x:.2f}" for x in load_before),
                    loadavg_after=" ".join(f"{x:.2f}" for x in load_after),
                    load_note=(f"load average {load_before[0]:.2f} -> {load_after[0]:.2f} (1 min); other processes "
                               f"used {busy:.1f} cores at the start; {os.cpu_count()} cores"),
                    **provenance(max(threads)))
    return ds


def table(ds) -> str:
    lines = [f"{'res':>5} {'hdx':>4} {'thr':>3} {'N':>7} {'pairs':>9} {'ns/pair':>8} {'ns/pair/core':>12} "
             f"{'step ms':>8} {'Mpart-steps/s':>13}"]
    for res in ds.resolution.values:
        for hdx in ds.hdx.values:
            for nt in ds.threads.values:
                s = ds.sel(resolution=res, hdx=hdx, threads=nt)
                lines.append(f"{res:>5} {hdx:>4} {nt:>3} {int(s.n_particles):>7} {int(s.pairs):>9} "
                             f"{float(s.ns_per_pair):>8.1f} {float(s.ns_per_pair_per_core):>12.1f} "
                             f"{float(s.step_s) * 1e3:>8.2f} {float(s.particle_steps_per_s) / 1e6:>13.3f}")
    lines.append(f"cached process start + first RHS: {float(ds.cached_start_s):.2f} s")
    lines.append(f"timed under: {ds.attrs.get('load_note', 'unrecorded load')}")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m sphverify.bench.throughput", description=__doc__.split("\n")[0],
                                allow_abbrev=False)
    p.add_argument("--out", default="reports/bench/solver_bench.nc",
                   help="output dataset (.nc); a benchmark dataset of sphverify's is replaced, any other file "
                        "only with --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace the output even if sphverify did not write it")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--resolutions", type=int, nargs="+", default=[100, 200])
    p.add_argument("--hdx", type=float, nargs="+", default=[1.3, 2.0])
    p.add_argument("--threads", type=int, nargs="+", default=None,
                   help="thread counts to time (default: 1 and 2, those the machine has)")
    p.add_argument("--crossover", metavar="FILE.nc", default=None,
                   help="instead: time one step on 1 vs 2 threads from 256 to 40000 particles (the thread policy's "
                        "measurement, solver.threads) and write it here")
    a = p.parse_args(argv)
    if not 1 <= a.repeats <= 100:
        raise ConfigError(f"--repeats: {a.repeats} is out of range [1, 100]")
    cores = numba.config.NUMBA_NUM_THREADS
    if a.threads is None:
        a.threads = [t for t in (1, 2) if t <= cores]
    bad = [t for t in a.threads if not 1 <= t <= cores]
    if bad:
        raise ConfigError(f"--threads: {bad[0]} is out of range [1, {cores}] (the Numba threads available)")
    # before any timing: a regenerated benchmark replaces its own file only
    check_output(a.crossover or a.out, "--crossover" if a.crossover else "--out", (".nc",), overwrite=a.overwrite,
                 replace_own=True)
    if a.crossover:
        ds = thread_crossover()
        print(f"load average before {ds.attrs['loadavg_before']}, after {ds.attrs['loadavg_after']}")
        write_dataset(ds, a.crossover)
        print(f"written {a.crossover}")
        return
    ds = run_benchmark(tuple(a.resolutions), tuple(a.hdx), tuple(a.threads), a.repeats)
    write_dataset(ds, a.out)
    print(table(ds))
    print(f"written {a.out}")


if __name__ == "__main__":
    from sphverify.cli import guarded_main

    sys.exit(guarded_main(main))
