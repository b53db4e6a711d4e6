"""Benchmark against a peer code: PySPH's own Taylor-Green example (EDAC scheme) against
sphverify's solver at equal error.

    python -m sphverify.bench.peer --nx 30 40 50 --out reports/bench/peer.nc

What it does, in order (all options are checked before any of it):

1. PySPH is installed on demand into a venv of its own (``--peer-venv``, default
   ``.cache/peer/venv``), never into the project's environment; a stamp file with the pinned
   set lets later calls reuse it. Its compiled-code cache lives inside that venv too (the
   peer processes get ``HOME=<venv>/home``), so nothing is written to the user's home.
2. For each ``--nx`` the example ``pysph.examples.taylor_green`` runs with ``--scheme edac``,
   its own defaults otherwise (h/dx 1, quintic spline, c0 = 10 U, its fixed dt), Re and final
   time from ``--re`` / ``--t-end``, one thread, output only at t = 0 and at the end (PySPH
   always writes the final time). A short run first warms PySPH's compile cache; the measured
   run's log is checked for compilation and the result recorded as ``peer_cache_warm``.
3. The output folder is read with PySPH's own loader (``pysph.solver.utils.load``, in the
   peer venv) into the particle format and scored by the case, as ``sphverify score`` does
   (``sphverify.external``: ``pysph.convert_folder``, ``score.score``); the error is the
   scored run's ``velocity_error_l1`` at t_end, the case's one formula.
4. Ours runs through the sphverify CLI as a subprocess (``--ours``, one option string per
   configuration), once to warm Numba's cache and the case's reference, then measured.
5. For each of our runs the peer's cost at the same error is found by log-log interpolation
   of the peer's (error, time) points (bracketing resolutions preferred; extrapolation is
   flagged), for solver-only and whole-process time; dataset to ``--out``, markdown table to
   stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphverify.cases import load_case
from sphverify.cases.taylor_green import CASE
from sphverify.config import ConfigError, RunConfig
from sphverify.cost import MAX_HOURS, MAX_STEPS, US_PER_SLOT_PER_RHS, allow_large_from_env, check_cost
from sphverify.external.pysph import convert_folder
from sphverify.external.pysph_env import (  # noqa: F401 (PYSPH_VERSION, PEER_PINS: re-exported)
    DEFAULT_VENV,
    PEER_PINS,
    PYSPH_VERSION,
    PeerError,
    _peer_env,
    _python,
    ensure_peer,
)
from sphverify.external.score import score
from sphverify.frontier import loglog_interpolate, pareto_front
from sphverify.io import check_output, read_dataset, write_dataset
from sphverify.provenance import provenance
from sphverify.runargs import RUN_FLAGS, run_parser

DEFAULT_WORK = Path(".cache/peer/work")
DEFAULT_NX = (30, 40, 50)
# PySPH's example hard-codes L = 1, U = 1 on the box [0, L]^2 with u = -U e^{bt} cos 2pi x
# sin 2pi y, v = U e^{bt} sin 2pi x cos 2pi y (read from its source): the same domain, origin
# and signs as sphverify's case. peer_attributes gives the scales by L and U anyway, so a change of the
# case's L or U stays correct.
PYSPH_L = 1.0
PYSPH_U = 1.0
# our configurations (sphverify run options; --re, --t-end, --threads, --out are set here);
# scheme 4 has no continuity equation, so no density diffusion
# 4 outputs (PySPH writes only the start and the end); the output count does not change the
# step (outputs are taken at the nearest step), only the metrics' cost
COMMON = "--integrator rk4 --cfl 2 --hdx 2 --shifting delta-plus --n-outputs 4"
DEFAULT_OURS = (
    f"--scheme 5 --resolution 40 {COMMON}",
    # the 0.020 level; resolutions 2 mod 4 (46, 50) put particle rows on the vortex's separatrices,
    # where they collapse (L1 0.064 at 46, 0.056 at 50 against 0.0167 at 52)
    f"--scheme 5 --resolution 52 {COMMON}",
    f"--scheme 5 --resolution 40 {COMMON} --diffusion antuono",
    f"--scheme 4 --resolution 44 {COMMON}",
)
RESERVED = ("--out", "--re", "--t-end", "--threads", "--quiet", "--overwrite", "--checkpoint", "--resume")
BIG_PFREQ = 10**9  # PySPH writes t = 0 and the final time regardless of --pfreq

# the small program run in the peer venv: PySPH's example class with the given argv (its own
# __main__ also runs its post_process, which plots with matplotlib: analysis, not the solver,
# and not installed)
PEER_RUN = "import sys\nfrom pysph.examples.taylor_green import TaylorGreen\nTaylorGreen().run(sys.argv[1:])\n"


def _timed_run(cmd, env):
    """Run ``cmd`` to completion: (result, whole-process seconds, load before, load after)."""
    load_before = _load()
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    process_s = time.perf_counter() - t0
    return r, process_s, load_before, _load()


# --------------------------------------------------------------------------------------------
# The error and the interpolation (pure functions, tested without PySPH)


def peer_attributes(nx, re_) -> dict:
    """The particle-format attributes of a run of PySPH's Taylor-Green example: the case, its
    parameters and PySPH's units (the case's L and L/U in PySPH's, which are L = U = 1)."""
    return {"case": "taylor-green", "scheme": "edac", "resolution": int(nx), "hdx": 1.0, "kernel": "quintic-spline",
            "re": float(re_), "mach": 0.1, "reference": "none",  # its c0 = 10 U
            "length_scale": PYSPH_L / CASE.L, "time_scale": (PYSPH_L / PYSPH_U) / (CASE.L / CASE.U)}


def score_peer_run(run, nx, re_):
    """A PySPH Taylor-Green run (a ``ParticleRun``) scored by the case: the run dataset."""
    run.attrs.update(peer_attributes(nx, re_))
    return score(run, load_case("taylor-green"))


# --------------------------------------------------------------------------------------------
# Options


@dataclass
class Options:
    nx: tuple
    t_end: float
    re: float
    peer_venv: Path
    work: Path
    ours: tuple
    out: Path
    overwrite: bool = False
    skip_warm: bool = False
    ours_args: tuple = ()


def _parser():
    p = argparse.ArgumentParser(prog="python -m sphverify.bench.peer", description=__doc__.split("\n\n")[0],
                                allow_abbrev=False)
    p.add_argument("--nx", nargs="+", default=list(DEFAULT_NX), help="PySPH resolutions (particles per side; "
                   f"default {' '.join(map(str, DEFAULT_NX))}; at least two)")
    p.add_argument("--t-end", default="2", help="final time (default 2)")
    p.add_argument("--re", default="100", help="Reynolds number (default 100)")
    p.add_argument("--peer-venv", default=str(DEFAULT_VENV), help=f"PySPH's venv (default {DEFAULT_VENV})")
    p.add_argument("--work", default=str(DEFAULT_WORK), help=f"folder of the runs' files (default {DEFAULT_WORK})")
    p.add_argument("--ours", action="append", default=None, metavar="OPTIONS",
                   help="one of our configurations as `sphverify run taylor-green` options (repeatable; "
                   "default: " + " | ".join(DEFAULT_OURS) + ")")
    p.add_argument("--out", default="reports/bench/peer.nc", help="output dataset (.nc)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--skip-warm", action="store_true", help="no warm-up runs (the cache state is still recorded)")
    p.add_argument("--allow-large", action="store_true", help="run past the cost limits (ours and the peer's)")
    return p


# PySPH's Taylor-Green example sets its fixed step from h0 = hdx L / nx (hdx 1), c0 = 10 U and
# nu = U L / Re: dt = min(0.25 h0 / (c0 + U), 0.125 h0^2 / nu) (its source). Its cost per
# particle-step is taken as ours at the same h/dx (cost.US_PER_SLOT_PER_RHS, 2 RHS), an
# order-of-magnitude estimate that serves the limits only.
PEER_HDX = 1.0
PEER_C0_OVER_U = 10.0


def peer_cost(nx: int, t_end: float, re_: float) -> tuple[int, float]:
    """(steps, single-thread hours) of one PySPH run at ``nx`` particles per side."""
    h0 = PEER_HDX * PYSPH_L / nx
    dt = min(0.25 * h0 / (PEER_C0_OVER_U + 1.0) / PYSPH_U, 0.125 * h0 * h0 / (PYSPH_U * PYSPH_L / re_))
    steps = int(math.ceil(t_end / dt))
    width = int(1.25 * math.pi * (3.0 * PEER_HDX) ** 2) + 8  # quintic support 3h
    hours = nx * nx * steps * 2 * width * US_PER_SLOT_PER_RHS * 1e-6 / 3600.0
    return steps, hours


def check_peer_cost(nx, t_end, re_, allow_large=False):
    """Refuse, before PySPH is installed, a peer run past cost.MAX_STEPS or MAX_HOURS."""
    if allow_large or allow_large_from_env():
        return
    for n in nx:
        steps, hours = peer_cost(n, t_end, re_)
        if steps > MAX_STEPS or hours > MAX_HOURS:
            raise ConfigError(f"--nx {n} --t-end {t_end:g}: PySPH's run would take about {steps:,} steps, "
                              f"{hours:.3g} h on one thread; above the limit of {MAX_STEPS:,} steps / {MAX_HOURS:g} h; "
                              "pass --allow-large to run it anyway")


def _number(text, name, kind, low, high):
    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: {text!r} is not {'an integer' if kind is int else 'a number'}") from None
    if not (isinstance(value, int) or math.isfinite(value)) or not (low <= value <= high):
        raise ConfigError(f"{name}: {text!r} is out of range [{low}, {high}]")
    return value


def parse_options(argv) -> Options:
    """Parse and check every option (raises ConfigError naming the option); creates nothing."""
    parser = _parser()

    def error(message):
        raise ConfigError(message)

    parser.error = error
    a = parser.parse_args(argv)
    nx = tuple(_number(v, "--nx", int, 8, 400) for v in a.nx)
    if len(set(nx)) < 2:
        raise ConfigError("--nx: give at least two different resolutions (the equal-error interpolation needs them)")
    nx = tuple(sorted(set(nx)))
    t_end = _number(a.t_end, "--t-end", float, 1e-3, 100.0)
    if t_end <= 0:
        raise ConfigError("--t-end: must be positive")
    re_ = _number(a.re, "--re", float, 1.0, 1e6)
    ours = tuple(a.ours) if a.ours else DEFAULT_OURS
    check_peer_cost(nx, t_end, re_, a.allow_large)
    ours_args = [_check_ours(spec, t_end, re_, a.allow_large) for spec in ours]
    if a.allow_large:  # our runs then pass the same limits
        ours_args = [args if "--allow-large" in args else [*args, "--allow-large"] for args in ours_args]
    for name, value in (("--peer-venv", a.peer_venv), ("--work", a.work)):
        if not str(value).strip():
            raise ConfigError(f"{name}: an empty path")
        if Path(value).exists() and not Path(value).is_dir():
            raise ConfigError(f"{name}: {value!r} exists and is not a folder")
    out = check_output(a.out, "--out", (".nc",), overwrite=a.overwrite)
    return Options(nx=nx, t_end=t_end, re=re_, peer_venv=Path(a.peer_venv), work=Path(a.work), ours=ours,
                   out=out, overwrite=a.overwrite, skip_warm=a.skip_warm, ours_args=tuple(ours_args))


def _check_ours(spec, t_end, re_, allow_large=False):
    """``spec`` split into arguments and checked as ``sphverify run`` checks them (the CLI's
    own parser, RunConfig and the cost limits), before PySPH is installed."""
    try:
        args = shlex.split(spec)
    except ValueError as e:
        raise ConfigError(f"--ours: {spec!r}: {e}") from None
    if not args:
        raise ConfigError("--ours: an empty configuration")
    for a in args:
        if a.split("=")[0] in RESERVED:
            raise ConfigError(f"--ours: {spec!r}: {a.split('=')[0]} is set by the benchmark itself")
    case = load_case("taylor-green")
    parser = run_parser(case)

    def error(message):
        raise ConfigError(f"--ours: {spec!r}: {message}")

    parser.error = error
    ns = parser.parse_args(["taylor-green", *args, "--out", "x.nc"])
    values = {k: v for k, v in vars(ns).items() if k not in RUN_FLAGS and v is not None}
    values.update(t_end=t_end, re=re_, threads=1)
    try:
        config = RunConfig.build(case, **values)
        check_cost(case, config, allow_large=allow_large or ns.allow_large)
    except ConfigError as e:
        raise ConfigError(f"--ours: {spec!r}: {e}") from None
    return args


# --------------------------------------------------------------------------------------------
# The peer venv


# --------------------------------------------------------------------------------------------
# Runs


def _load():
    return [round(v, 2) for v in os.getloadavg()]


def peer_command(venv: Path, nx, t_end, re_, outdir: Path, extra=()):
    return [str(_python(venv)), "-c", PEER_RUN, "--scheme", "edac", "--re", repr(re_), "--tf", repr(t_end),
            "--nx", str(nx), "--no-openmp", "--pfreq", str(BIG_PFREQ), "-d", str(outdir), *extra]


def run_peer(venv: Path, nx, t_end, re_, work: Path, warm=True, log=print) -> dict:
    venv = venv.absolute()
    env = _peer_env(venv)
    base = (work / f"pysph_nx{nx}").absolute()
    if warm:
        wdir = base.with_name(base.name + "_warm")
        r = subprocess.run(peer_command(venv, nx, t_end, re_, wdir, ("--max-steps", "1", "--disable-output")),
                           capture_output=True, text=True, env=env)
        if r.returncode != 0:
            raise PeerError(f"PySPH warm-up run nx {nx} failed (exit {r.returncode}): {_last_line(r.stderr)}")
    outdir = base
    cmd = peer_command(venv, nx, t_end, re_, outdir)
    r, process_s, load_before, load_after = _timed_run(cmd, env)
    if r.returncode != 0:
        raise PeerError(f"PySPH run nx {nx} failed (exit {r.returncode}): {_last_line(r.stderr)}; output in {outdir}")
    logfile = next(iter(sorted(outdir.glob("*.log"))), None)
    text = logfile.read_text(errors="replace") if logfile else ""
    run_took = _parse_float(r"Run took:\s*([0-9.eE+-]+)\s*secs", text + r.stdout, "Run took", outdir)
    setup_took = _parse_float(r"Setup took:\s*([0-9.eE+-]+)\s*secs", text + r.stdout, "Setup took", outdir)
    m = re.search(r"nfluid\s*=\s*(\d+),\s*dt\s*=\s*([0-9.eE+-]+)", r.stdout)
    n_fluid = int(m.group(1)) if m else -1
    compiled = "Compiling code" in text
    _final_output(outdir)  # PySPH wrote something
    run = convert_folder(outdir, venv=venv)
    ds = score_peer_run(run, nx, re_)
    t_last = float(ds["time"].values[-1])
    if abs(t_last - t_end) > 1e-9 * max(1.0, t_end):
        raise PeerError(f"PySPH's last output in {outdir} is at t = {t_last}, not t_end = {t_end}")
    err = float(ds["velocity_error_l1"].values[-1])
    n = int(ds.attrs["n_particles"])
    if n_fluid >= 0 and n_fluid != n:
        raise PeerError(f"PySPH nx {nx}: {n} particles in the output, {n_fluid} in its log")
    rec = dict(nx=int(nx), n_particles=n, n_steps=int(run.attrs["n_steps"]), dt=float(run.attrs["dt"]), error=err,
               solver_s=run_took, setup_s=setup_took, process_s=process_s, cache_warm=not compiled,
               load_before=load_before, load_after=load_after, command=shlex.join(cmd[:1] + ["-c", "<run example>"]
                                                                              + cmd[3:]))
    log(f"  peer nx {nx}: {n} particles, {rec['n_steps']} steps, error {err:.4g}, solver {run_took:.2f} s, "
        f"process {process_s:.2f} s, cache {'warm' if rec['cache_warm'] else 'COLD'}, load {load_before}->{load_after}")
    return rec


def ours_command(args, t_end, re_, out: Path):
    return [sys.executable, "-m", "sphverify.cli", "run", "taylor-green", *args, "--re", repr(re_),
            "--t-end", repr(t_end), "--threads", "1", "--quiet", "--overwrite", "--out", str(out)]


def run_ours(args, t_end, re_, work: Path, index: int, warm=True, log=print) -> dict:
    env = dict(os.environ)  # the one cache folder of sphverify (SPHVERIFY_CACHE_DIR if the user set it)
    env.update(OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    work = work.absolute()
    if warm:
        # the same run once before the measured one: it compiles (or loads) the configuration's
        # right-hand side and computes the case's reference for this flow up to t_end, both
        # cached, so the measured run costs what a user's second run of the flow costs (a
        # shorter warm-up left the reference's march to t_end inside the measured process)
        wcmd = ours_command(args, t_end, re_, work / f"ours_{index}_warm.nc")
        r = subprocess.run(wcmd, capture_output=True, text=True, env=env)
        if r.returncode != 0:
            raise PeerError(f"our warm-up run {shlex.join(args)} failed: {_last_line(r.stderr)}")
    out = work / f"ours_{index}.nc"
    cmd = ours_command(args, t_end, re_, out)
    r, process_s, load_before, load_after = _timed_run(cmd, env)
    if r.returncode != 0:
        raise PeerError(f"our run {shlex.join(args)} failed (exit {r.returncode}): {_last_line(r.stderr)}")
    ds = read_dataset(out)
    if ds.attrs.get("status") != "ok":
        raise PeerError(f"our run {shlex.join(args)} ended with status {ds.attrs.get('status')}")
    t_last = float(ds["time"].values[-1])
    if abs(t_last - t_end) > 1e-9 * max(1.0, t_end):
        raise PeerError(f"our run {shlex.join(args)} ended at t = {t_last}, not {t_end}")
    cfg = json.loads(ds.attrs["config"])
    rec = dict(label=shlex.join(args), scheme=str(cfg["scheme"]), resolution=int(cfg["resolution"]),
               n_particles=int(ds.attrs["n_particles"]), n_steps=int(ds.attrs["n_steps"]), dt=float(ds.attrs["dt"]),
               error=float(ds["velocity_error_l1"].values[-1]), solver_s=float(ds.attrs.get("solver_time_s", ds.attrs["run_time_s"])),
               process_s=process_s, load_before=load_before, load_after=load_after,
               command=shlex.join(["sphverify"] + cmd[3:]))
    log(f"  ours {rec['label']}: {rec['n_particles']} particles, {rec['n_steps']} steps, error {rec['error']:.4g}, "
        f"solver {rec['solver_s']:.2f} s, process {process_s:.2f} s, load {load_before}->{load_after}")
    return rec


def _parse_float(pattern, text, what, where):
    m = re.findall(pattern, text)
    if not m:
        raise PeerError(f"PySPH's log in {where} has no {what!r} line")
    return float(m[-1])


def _final_output(outdir: Path) -> Path:
    files = sorted(outdir.glob("*_[0-9]*.npz"), key=lambda p: int(re.findall(r"_(\d+)\.npz$", p.name)[0]))
    if not files:
        raise PeerError(f"PySPH wrote no output in {outdir}")
    return files[-1]


def _last_line(text):
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return lines[-1][:300] if lines else "no message"


# --------------------------------------------------------------------------------------------
# Equal-error table and dataset


def pareto(ours, key="solver_s"):
    """Per our run: whether it is on the Pareto front of ours (``frontier.pareto_front``:
    no other run of ours as cheap and as accurate, one of them strictly)."""
    return pareto_front([o[key] for o in ours], [o["error"] for o in ours]).tolist()


def equal_error(peer, ours):
    """Per our run: the peer's solver and process time at our error (log-log interpolation),
    the ratios peer / ours, and as a check without interpolation the cheapest measured peer run
    whose error is at most ours (nx 0 if none is)."""
    errors = [p["error"] for p in peer]
    rows = []
    for o, front in zip(ours, pareto(ours)):
        solver, extrap, pair = loglog_interpolate(errors, [p["solver_s"] for p in peer], o["error"])
        process, _, _ = loglog_interpolate(errors, [p["process_s"] for p in peer], o["error"])
        better = [p for p in peer if p["error"] <= o["error"]]
        cheapest = min(better, key=lambda p: p["solver_s"]) if better else None
        rows.append(dict(peer_solver_s=solver, peer_process_s=process, extrapolated=extrap,
                         from_nx=f"{peer[pair[0]]['nx']}-{peer[pair[1]]['nx']}",
                         ratio_solver=solver / o["solver_s"], ratio_process=process / o["process_s"],
                         ours_cheapest=front, measured_nx=cheapest["nx"] if cheapest else 0,
                         measured_solver_s=cheapest["solver_s"] if cheapest else float("nan"),
                         measured_ratio_solver=cheapest["solver_s"] / o["solver_s"] if cheapest else float("nan")))
    return rows


def build_dataset(peer, ours, rows, opts: Options, version, commands, load_start, load_end):
    import xarray as xr


    pv = {f"peer_{k}": ("peer_run", np.array([p[k] for p in peer]))
          for k in ("nx", "n_particles", "n_steps", "dt", "error", "solver_s", "setup_s", "process_s", "cache_warm")}
    pv.update({f"peer_load1_{w}": ("peer_run", np.array([p[f"load_{w}"][0] for p in peer]))
               for w in ("before", "after")})
    ov = {f"ours_{k}": ("ours_run", np.array([o[k] for o in ours]))
          for k in ("label", "scheme", "resolution", "n_particles", "n_steps", "dt", "error", "solver_s", "process_s")}
    ov.update({f"ours_load1_{w}": ("ours_run", np.array([o[f"load_{w}"][0] for o in ours]))
               for w in ("before", "after")})
    ev = {f"equal_error_{k}": ("ours_run", np.array([r[k] for r in rows]))
          for k in ("peer_solver_s", "peer_process_s", "extrapolated", "from_nx", "ratio_solver", "ratio_process",
                    "ours_cheapest", "measured_nx", "measured_solver_s", "measured_ratio_solver")}
    ds = xr.Dataset({**pv, **ov, **ev})
    for k in ("peer_cache_warm", "equal_error_extrapolated", "equal_error_ours_cheapest"):
        ds[k] = ds[k].astype("int8")
    attrs = {
        "peer_cache_warm": "1: the measured PySPH run compiled nothing (its log has no 'Compiling code')",
        "peer_error": "relative L1 vector velocity error at t_end, TaylorGreen.velocity_error_l1 of the run "
        "scored by sphverify.external.score",
        "ours_error": "the same metric of our run (its velocity_error_l1 at t_end)",
        "peer_solver_s": "PySPH's 'Run took' (its time loop)", "ours_solver_s": "solver_time_s of our dataset (the time loop without metrics and reference)",
        "peer_process_s": "whole process, subprocess start to end", "ours_process_s": "whole process, subprocess "
        "start to end", "equal_error_extrapolated": "1: our error is outside the peer's errors (power law extended)",
        "equal_error_ratio_solver": "peer solver time at our error / ours",
        "equal_error_ratio_process": "peer process time at our error / ours",
        "equal_error_ours_cheapest": "1: no other of our runs has an error as small at a lower solver time",
        "equal_error_measured_nx": "cheapest measured peer run with an error at most ours (0: none)",
        "equal_error_measured_solver_s": "its solver time", "equal_error_measured_ratio_solver": "its solver time "
        "/ ours",
    }
    for k, v in attrs.items():
        ds[k].attrs["long_name"] = v
    for k in ("peer_dt", "ours_dt"):  # the time step, in the case's time scale (CF: units 1 + units_scale)
        ds[k].attrs["units"] = "L/U"
    ds.attrs.update(
        title="Taylor-Green at equal error: PySPH (EDAC, its own example) against sphverify",
        pysph_version=version, peer_pins=" ".join(PEER_PINS), t_end=opts.t_end, re=opts.re,
        peer_threads=1, ours_threads=1,
        commands=json.dumps(commands), load_average_start=json.dumps(load_start),
        load_average_end=json.dumps(load_end),
        **provenance(1),
    )
    return ds


def markdown(peer, ours, rows, load_start, load_end) -> str:
    out = ["| PySPH EDAC nx | particles | steps | dt | L1 error | solver s | process s | cache | load 1 min before/after |",
           "|---|---|---|---|---|---|---|---|---|"]
    for p in peer:
        out.append(f"| {p['nx']} | {p['n_particles']} | {p['n_steps']} | {p['dt']:.3g} | {p['error']:.4f} | "
                   f"{p['solver_s']:.1f} | {p['process_s']:.1f} | {'warm' if p['cache_warm'] else 'cold'} | "
                   f"{p['load_before'][0]} / {p['load_after'][0]} |")
    out += ["", "| ours | particles | steps | dt | L1 error | solver s | process s | load 1 min before/after | "
            "PySPH solver s at this error | PySPH process s at this error | from nx | ratio solver | ratio process | "
            "cheapest of ours | cheapest PySPH run with error <= ours: nx, solver s, ratio |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for o, r in zip(ours, rows):
        flag = " (extrapolated)" if r["extrapolated"] else ""
        out.append(f"| {o['label']} | {o['n_particles']} | {o['n_steps']} | {o['dt']:.3g} | {o['error']:.4f} | "
                   f"{o['solver_s']:.1f} | {o['process_s']:.1f} | {o['load_before'][0]} / {o['load_after'][0]} | "
                   f"{r['peer_solver_s']:.1f}{flag} | {r['peer_process_s']:.1f}{flag} | {r['from_nx']} | "
                   f"{r['ratio_solver']:.1f} | {r['ratio_process']:.1f} | {'yes' if r['ours_cheapest'] else 'no'} | "
                   + (f"{r['measured_nx']}, {r['measured_solver_s']:.1f}, {r['measured_ratio_solver']:.1f} |"
                      if r["measured_nx"] else "none |"))
    out += ["", f"load average (1, 5, 15 min) at start {load_start}, at end {load_end}"]
    return "\n".join(out)


# --------------------------------------------------------------------------------------------


def run(opts: Options, log=print):
    load_start = _load()
    version = ensure_peer(opts.peer_venv, log=log)
    opts.work.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="peer-", dir=opts.work))
    log(f"work folder {work}; load average {load_start}")
    peer = [run_peer(opts.peer_venv, nx, opts.t_end, opts.re, work, warm=not opts.skip_warm, log=log)
            for nx in opts.nx]
    ours = [run_ours(args, opts.t_end, opts.re, work, k, warm=not opts.skip_warm, log=log)
            for k, args in enumerate(opts.ours_args)]
    load_end = _load()
    rows = equal_error(peer, ours)
    commands = {"peer": [p["command"] for p in peer], "peer_program": PEER_RUN, "ours": [o["command"] for o in ours],
                "benchmark": shlex.join(["python", "-m", "sphverify.bench.peer", *sys.argv[1:]])}
    ds = build_dataset(peer, ours, rows, opts, version, commands, load_start, load_end)
    write_dataset(ds, opts.out)
    table = markdown(peer, ours, rows, load_start, load_end)
    print(table)
    log(f"wrote {opts.out}")
    return ds, table


def main(argv=None) -> int:
    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    try:
        opts = parse_options(sys.argv[1:] if argv is None else argv)
        run(opts, log=log)
    except (ConfigError, PeerError) as e:
        print(f"sphverify.bench.peer: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sphverify.bench.peer: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        print(f"sphverify.bench.peer: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
