"""Performance goals of the solver, each a ratio measured in one run (``make bench``):

- **neighbour share**: the fraction of a shifted run's wall time spent building neighbour
  lists and reordering particles (Taylor-Green, scheme 5 + MG, RK4 at CFL 2, delta+ shifting,
  the default skin; ``Simulation.neighbour_time``), with the rebuilds per step;
- **diffusion ratio**: the same run with Antuono density diffusion (exact pre-pass gradient,
  and the lagged gradient of ``--diffusion antuono-lagged``) over the run without it, timed
  round-robin (alternating samples, median of the per-pair ratios), so that a
  change of the machine's load hits both;
- **symplectic right-hand sides per step** with delta+ shifting (a count, not a time);
- **threads**: steps per second on 1 and 2 fixed threads and with the default (the policy's
  start plus ``ThreadTuner``), round-robin, on a quiet machine and again while one competing
  CPU-bound process runs (started and stopped by the benchmark), so both ratios come from one run;
- **cold start**: a fresh process with empty Numba and generated-code caches running the
  smallest Taylor-Green run, against the same process with warm caches.

Writes an xarray dataset and prints a table; the load average is recorded with each part.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import xarray as xr

from sphverify.io import write_dataset
from sphverify.provenance import provenance

SHIFTED = dict(scheme="5", viscosity="mg", integrator="rk4", cfl=2.0, hdx=2.0, shifting="delta-plus")


def _sim(resolution, threads=1, **options):
    from sphverify.cases import load_case
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    case = load_case("taylor-green")
    kw = {**SHIFTED, **options}
    return build_simulation(case, RunConfig.build(case, resolution=resolution, threads=threads, **kw))


def _load():
    return float(os.getloadavg()[0])


def neighbour_share(resolution=80, steps=80):
    """(share of wall time in neighbour upkeep, shifting share, rebuilds per step, seconds per
    step) of a shifted run on one thread."""
    sim = _sim(resolution)
    sim.step()  # compile / warm
    n0, s0, r0 = sim.neighbour_time, sim.shift_time, sim.n_rebuilds
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wall = time.perf_counter() - t0
    return ((sim.neighbour_time - n0) / wall, (sim.shift_time - s0) / wall, (sim.n_rebuilds - r0) / steps,
            wall / steps)


def _round_robin(sims: dict, repeats: int, sample_s: float, clock=time.perf_counter) -> dict:
    """Median seconds per step of each simulation, timed in alternating samples. ``clock``:
    wall time (thread comparisons) or ``time.process_time`` (one-thread comparisons: the CPU
    time of this process, which another process's load disturbs less than the wall clock)."""
    for s in sims.values():
        s.step()
    per = {}
    for k, s in sims.items():
        t0 = clock()
        s.step()
        per[k] = max(1e-6, clock() - t0)
    out = {k: [] for k in sims}
    for _ in range(repeats):
        for k, s in sims.items():
            n = max(2, int(sample_s / per[k]))
            t0 = clock()
            for _ in range(n):
                s.step()
            out[k].append((clock() - t0) / n)
    return {k: float(np.median(v)) for k, v in out.items()}


def diffusion_ratio(resolution=80, repeats=5, sample_s=0.6):
    """CPU seconds per step with Antuono diffusion (exact pre-pass gradient, and lagged) over
    without (same shifted run, one thread)."""
    t = _round_robin({"none": _sim(resolution), "antuono": _sim(resolution, diffusion="antuono"),
                      "antuono-lagged": _sim(resolution, diffusion="antuono-lagged")}, repeats, sample_s,
                     clock=time.process_time)
    return t["antuono"] / t["none"], t["antuono-lagged"] / t["none"], t


def symplectic_rhs_per_step(resolution=40, steps=20):
    sim = _sim(resolution, integrator="symplectic", cfl=1.0)
    sim.step()
    h0 = sim.n_rhs
    for _ in range(steps):
        sim.step()
    return (sim.n_rhs - h0) / steps


def cfl_accuracy(resolution=40, cfls=(0.5, 1.0, 2.0), t_end=2.0):
    """What the time step costs in accuracy: Taylor-Green L1 velocity error at ``t_end`` and
    CPU seconds of the run loop at each RK4 CFL number (the shifted run, no diffusion), so a
    claim made at CFL 2 has its error beside it. Returns [(cfl, steps, l1, cpu_s)]."""
    from sphverify.cases import load_case
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    case = load_case("taylor-green")
    out = []
    for cfl in cfls:
        cfg = RunConfig.build(case, resolution=resolution, threads=1, **{**SHIFTED, "cfl": cfl})
        sim = build_simulation(case, cfg)
        steps = int(round(t_end / sim.dt))
        sim.dt = t_end / steps
        t0 = time.process_time()
        for _ in range(steps):
            sim.step()
        cpu = time.process_time() - t0
        out.append((cfl, steps, case.velocity_error_l1(sim.state.pos, sim.state.vel, sim.time, cfg.re), cpu))
    return out


def _competitor():
    """One CPU-bound process (what another user's job does to a shared machine)."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def thread_ratios(resolution=100, repeats=5, sample_s=2.0):
    """Seconds per step of 1 thread, 2 threads and the default (tuned), quiet and under one
    competing busy process. Scheme 5 + MG, RK4, no shifting (the default study's run)."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        return None
    opts = dict(shifting="none", cfl=0.5, hdx=2.0)
    result = {}
    for phase in ("quiet", "one busy process"):
        proc = _competitor() if phase != "quiet" else None
        try:
            if proc is not None:
                time.sleep(1.0)  # the runs start on a machine already loaded, as a user's would
            sims = {"1": _sim(resolution, 1, **opts), "2": _sim(resolution, 2, **opts),
                    "default": _sim(resolution, None, **opts)}
            load = _load()
            t = _round_robin(sims, repeats, sample_s)
        finally:
            if proc is not None:
                proc.kill()
                proc.wait()
        tuner = sims["default"].thread_tuner
        result[phase] = dict(t, load=load, tuning=tuner.summary() if tuner is not None else "not tuned")
        time.sleep(1.0)
    return result


def cold_start():
    """(cold, warm) seconds of ``sphverify run taylor-green --resolution 16 --t-end 0.01`` in a
    fresh process: empty caches, then the same caches again."""
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=os.path.join(d, "numba"), SPHVERIFY_CACHE_DIR=os.path.join(d, "gen"))
        cmd = [sys.executable, "-m", "sphverify.cli", "run", "taylor-green", "--resolution", "16", "--t-end", "0.01",
               "--n-outputs", "1", "--threads", "1", "--quiet", "--overwrite", "--out", os.path.join(d, "run.nc")]
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return times[0], times[1]


def run_goals(resolution=80, thread_resolution=100, progress=print) -> xr.Dataset:
    load0 = os.getloadavg()
    attrs = {}
    share, shift, rebuilds, step_s = neighbour_share(resolution)
    attrs["neighbour_load1"] = _load()
    progress(f"neighbour upkeep {100 * share:.1f} % of a shifted run ({rebuilds:.2f} rebuilds/step, shifting "
             f"{100 * shift:.1f} %, {step_s * 1e3:.2f} ms/step)")
    ratio, lagged_ratio, per = diffusion_ratio(resolution)
    attrs["diffusion_load1"] = _load()
    progress(f"Antuono diffusion: {ratio:.2f}x the run without it, lagged gradient {lagged_ratio:.2f}x "
             f"({per['antuono'] * 1e3:.2f} / {per['antuono-lagged'] * 1e3:.2f} vs {per['none'] * 1e3:.2f} ms/step)")
    cfl_rows = cfl_accuracy()
    for cfl, steps, err, cpu in cfl_rows:
        progress(f"CFL {cfl:g}: {steps} steps, L1 {err:.4f} at t = 2, {cpu:.2f} CPU s (res 40)")
    rps = symplectic_rhs_per_step()
    progress(f"symplectic + delta+ shifting: {rps:.2f} right-hand sides per step")
    thr = thread_ratios(thread_resolution)
    cold, warm = cold_start()
    progress(f"cold start {cold:.1f} s, warm {warm:.1f} s")
    data = {
        "neighbour_share": ((), share, {"long_name": "neighbour builds + reorderings / wall time, shifted run"}),
        "shifting_share": ((), shift, {"long_name": "shifting passes / wall time (incl. any rebuild they trigger)"}),
        "rebuilds_per_step": ((), rebuilds),
        "shifted_step_s": ((), step_s),
        "diffusion_ratio": ((), ratio, {"long_name": "time per step with Antuono diffusion / without"}),
        "lagged_diffusion_ratio": ((), lagged_ratio, {"long_name": "time per step with Antuono diffusion, lagged "
                                                                  "gradient (antuono-lagged) / without"}),
        "symplectic_rhs_per_step": ((), rps),
        "cold_start_s": ((), cold), "warm_start_s": ((), warm),
    }
    coords = {"cfl": [r[0] for r in cfl_rows]}
    data["cfl_steps"] = (("cfl",), [r[1] for r in cfl_rows])
    data["cfl_l1_error"] = (("cfl",), [r[2] for r in cfl_rows], {"long_name": "Taylor-Green L1 velocity error at "
                                                                   "t = 2, res 40, RK4, delta+ shifting"})
    data["cfl_cpu_s"] = (("cfl",), [r[3] for r in cfl_rows])
    if thr is not None:
        phases = list(thr)
        for k in ("1", "2", "default"):
            data[f"step_s_threads_{k}"] = (("load_phase",), [thr[p][k] for p in phases])
        data["speedup_2_threads"] = (("load_phase",), [thr[p]["1"] / thr[p]["2"] for p in phases])
        data["speedup_default"] = (("load_phase",), [thr[p]["1"] / thr[p]["default"] for p in phases])
        data["load1_during"] = (("load_phase",), [thr[p]["load"] for p in phases])
        data["tuning"] = (("load_phase",), [thr[p]["tuning"] for p in phases])
        coords["load_phase"] = phases
        for p in phases:
            progress(f"threads, {p} (load {thr[p]['load']:.2f}): 2 threads {thr[p]['1'] / thr[p]['2']:.2f}x, "
                     f"default {thr[p]['1'] / thr[p]['default']:.2f}x one thread ({thr[p]['tuning']})")
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(resolution=resolution, thread_resolution=thread_resolution, run=str(SHIFTED),
                    loadavg_before=" ".join(f"{x:.2f}" for x in load0),
                    loadavg_after=" ".join(f"{x:.2f}" for x in os.getloadavg()), **attrs, **provenance(1))
    return ds


def goal_verdict(value: float, op: str, bound: float) -> str:
    """PASS / FAIL of a measured ratio against its goal (``op``: "<=", ">=" or "=="); the
    benchmark is one run on a shared machine, so a verdict near the bound is a single sample."""
    if value != value:  # NaN: not measured
        return "INCONCLUSIVE"
    ok = {"<=": value <= bound, ">=": value >= bound, "==": abs(value - bound) < 1e-9}[op]
    return "PASS" if ok else "FAIL"


def table(ds) -> str:
    def goal(value, op, bound, shown):
        return f"{op} {shown}", goal_verdict(float(value), op, bound)

    rows = [
        ("neighbour upkeep, shifted run", f"{100 * float(ds.neighbour_share):.1f} %",
         *goal(ds.neighbour_share, "<=", 0.10, "10 %")),
        ("rebuilds per step", f"{float(ds.rebuilds_per_step):.2f}", "", ""),
        ("shifting pass", f"{100 * float(ds.shifting_share):.1f} %", "", ""),
        ("Antuono diffusion / none", f"{float(ds.diffusion_ratio):.2f}x", *goal(ds.diffusion_ratio, "<=", 1.3, "1.3x")),
        ("Antuono, lagged gradient / none", f"{float(ds.lagged_diffusion_ratio):.2f}x",
         *goal(ds.lagged_diffusion_ratio, "<=", 1.3, "1.3x")),
        ("symplectic + shifting RHS/step", f"{float(ds.symplectic_rhs_per_step):.2f}",
         *goal(ds.symplectic_rhs_per_step, "==", 2.0, "2")),
        ("cold start (empty caches)", f"{float(ds.cold_start_s):.1f} s (warm {float(ds.warm_start_s):.1f} s)", "", ""),
    ]
    for c in ds.cfl.values:
        s = ds.sel(cfl=c)
        rows.append((f"RK4 CFL {c:g}, res 40, t = 2", f"L1 {float(s.cfl_l1_error):.4f}, {int(s.cfl_steps)} steps, "
                     f"{float(s.cfl_cpu_s):.2f} CPU s", "", ""))
    if "load_phase" in ds.coords:
        for p in ds.load_phase.values:
            s = ds.sel(load_phase=p)
            rows.append((f"2 threads / 1, {p}", f"{float(s.speedup_2_threads):.2f}x",
                         *(goal(s.speedup_2_threads, ">=", 1.8, "1.8x") if p == "quiet" else ("", ""))))
            rows.append((f"default threads / 1, {p}", f"{float(s.speedup_default):.2f}x ({str(s.tuning.values)})",
                         *goal(s.speedup_default, ">=", 1.0, "1.0x")))
    w = max(len(r[0]) for r in rows)
    lines = [f"| {'measure':{w}} | value | goal | verdict |", f"|{'-' * (w + 2)}|---|---|---|"]
    lines += [f"| {a:{w}} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines.append(f"load average {ds.attrs['loadavg_before']} -> {ds.attrs['loadavg_after']}")
    return "\n".join(lines)


def main(argv=None):
    from sphverify.config import ConfigError
    from sphverify.io import check_output

    p = argparse.ArgumentParser(prog="python -m sphverify.bench_goals", description=__doc__.split("\n")[0],
                                allow_abbrev=False)
    p.add_argument("--out", default="reports/bench/goals.nc",
                   help="output dataset (.nc); a benchmark dataset of sphverify's is replaced, any other file "
                        "only with --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace --out even if sphverify did not write it")
    p.add_argument("--resolution", type=int, default=80, help="Taylor-Green resolution of the goals (16-400)")
    p.add_argument("--thread-resolution", type=int, default=100, help="resolution of the thread timings (16-400)")
    a = p.parse_args(argv)
    for name, v in (("--resolution", a.resolution), ("--thread-resolution", a.thread_resolution)):
        if not 16 <= v <= 400:
            raise ConfigError(f"{name}: {v} is out of range [16, 400]")
    # before any of the minutes of benchmark: a regenerated benchmark replaces its own file only
    check_output(a.out, "--out", (".nc",), overwrite=a.overwrite, replace_own=True)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    ds = run_goals(a.resolution, a.thread_resolution)
    write_dataset(ds, a.out)
    print(table(ds))
    print(f"written {a.out}")


if __name__ == "__main__":
    from sphverify.cli import guarded_main

    sys.exit(guarded_main(main))
