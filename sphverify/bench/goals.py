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
- **cold start**: a fresh process with an empty cache folder (generated code, Numba's cache,
  references) running the smallest Taylor-Green run, against the same process with warm caches;
- **reference cost**: the default Taylor-Green run of the issue's command line (res 40, t = 2,
  one thread) in fresh processes sharing an empty cache folder: the first (marches the
  weakly-compressible reference), a second identical one (loads it: its ``reference_time_s``),
  and the same run with ``--reference none``; the whole-process CPU time of the warm run over
  the run without the reference (goal <= 1.2x), so the machine's load hits both alike.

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

from sphverify.cases import load_case
from sphverify.config import ConfigError, RunConfig
from sphverify.io import check_output, read_dataset, write_dataset
from sphverify.provenance import provenance
from sphverify.runner import build_simulation

SHIFTED = dict(scheme="5", viscosity="mg", integrator="rk4", cfl=2.0, hdx=2.0, shifting="delta-plus")


def _sim(resolution, threads=1, **options):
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


def _child_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _fresh_cache_env(folder) -> dict:
    """The environment of a process whose whole cache is ``folder`` (NUMBA_CACHE_DIR unset, so
    Numba's cache follows the toolkit's folder)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["SPHVERIFY_CACHE_DIR"] = str(folder)
    return env


def cold_start():
    """(cold, warm) seconds of ``sphverify run taylor-green --resolution 16 --t-end 0.01`` in a
    fresh process: an empty cache folder, then the same folder again."""
    with tempfile.TemporaryDirectory() as d:
        env = _fresh_cache_env(os.path.join(d, "cache"))
        cmd = [sys.executable, "-m", "sphverify.cli", "run", "taylor-green", "--resolution", "16", "--t-end", "0.01",
               "--n-outputs", "1", "--threads", "1", "--quiet", "--overwrite", "--out", os.path.join(d, "run.nc")]
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return times[0], times[1]


REFERENCE_RUN = ["taylor-green", "--scheme", "5", "--viscosity", "mg", "--resolution", "40", "--hdx", "2",
                 "--cfl", "2", "--shifting", "delta-plus", "--t-end", "2", "--threads", "1"]


def reference_cost() -> dict:
    """Timings of ``REFERENCE_RUN`` in fresh processes sharing one empty cache folder: the
    first run (cold reference), a second identical run, and ``--reference none`` (twice each
    after the first, alternating); per run the dataset's clocks and the process's CPU time."""
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = _fresh_cache_env(os.path.join(d, "cache"))
        for label in ("first", "warm", "none", "warm2", "none2"):
            path = os.path.join(d, f"{label}.nc")
            extra = ["--reference", "none"] if label.startswith("none") else []
            cpu0 = _child_cpu()
            subprocess.run([sys.executable, "-m", "sphverify.cli", "run", *REFERENCE_RUN, *extra, "--quiet",
                            "--overwrite", "--out", path], env=env, check=True, capture_output=True)
            ds = read_dataset(path)
            out[label] = {k: float(ds.attrs[k]) for k in ("solver_time_s", "reference_time_s", "wall_time_s")}
            out[label]["cpu_s"] = _child_cpu() - cpu0
            out[label]["load"] = _load()
            ds.close()
    return out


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
    ref = reference_cost()
    ref_ratio = (ref["warm"]["cpu_s"] + ref["warm2"]["cpu_s"]) / (ref["none"]["cpu_s"] + ref["none2"]["cpu_s"])
    progress(f"reference: first run {ref['first']['reference_time_s']:.2f} s, later runs "
             f"{ref['warm']['reference_time_s']:.2f} / {ref['warm2']['reference_time_s']:.2f} s; warm / none "
             f"process CPU {ref_ratio:.2f}x (load {ref['none2']['load']:.2f})")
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
        "reference_first_s": ((), ref["first"]["reference_time_s"],
                              {"long_name": "reference_time_s of the first default Taylor-Green run (the march)"}),
        "reference_warm_s": ((), max(ref["warm"]["reference_time_s"], ref["warm2"]["reference_time_s"]),
                             {"long_name": "reference_time_s of a later identical run (the larger of two)"}),
        "reference_warm_ratio": ((), ref_ratio, {"long_name": "process CPU of the default Taylor-Green run with a "
                                                              "warm reference / with --reference none"}),
        "reference_run_solver_s": ((), ref["none"]["solver_time_s"]),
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
        ("reference, first run", f"{float(ds.reference_first_s):.1f} s", "", ""),
        ("reference, later identical run", f"{float(ds.reference_warm_s):.2f} s",
         *goal(ds.reference_warm_s, "<=", 0.5, "0.5 s")),
        ("warm reference / --reference none (CPU)", f"{float(ds.reference_warm_ratio):.2f}x",
         *goal(ds.reference_warm_ratio, "<=", 1.2, "1.2x")),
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
    p = argparse.ArgumentParser(prog="python -m sphverify.bench.goals", description=__doc__.split("\n")[0],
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
