"""Largest stable CFL number per scheme x integrator x viscosity x diffusion.

``sphverify stability --out FILE.nc --figure FILE.png [--quick]`` bisects, for every
combination of the lists given (defaults: all schemes, both integrators, every viscous term,
every density diffusion where it is defined, i.e. schemes 2 and 5), on the acoustic CFL number
``dt = cfl h / c0`` and records the largest CFL found stable, on Taylor-Green, the oscillating
drop and the hydrostatic column.

Definition of "stable" (one probe = one run of the case at one CFL, settings in
``CASE_SETTINGS``): the run is stable when all three hold

1. it reaches ``t_end`` with status ``ok``: no ``SimulationUnstable`` diagnosis (non-finite
   state, density outside [0.5, 1.5] rho0, a speed above c0, a particle through a wall) and
   no exception;
2. ``max_t |energy_balance_residual| <= ENERGY_FRACTION * E_scale`` (5 %), the residual being
   ``E_k + E_p + E_c + E_v + E_d`` minus its initial value, and ``E_scale`` the case's energy
   scale: Taylor-Green ``E_k(0)`` (= rho0 U^2 L^2 / 4), oscillating drop ``E_k(0)``
   (= pi rho0 A0^2 R^4 / 4, equal to the oscillation's potential energy), hydrostatic column
   ``rho0 g H^2 W / 2`` (its potential energy; E_k(0) = 0 there);
3. the case's error metric stays below its bound: Taylor-Green ``max_t velocity_error_l1 <
   0.2`` (measured 0.037 at t = 0.1 for every scheme, so 5x margin), drop
   ``semi_axis_error_max < 0.2 R`` (measured 0.07 at resolution 10), hydrostatic
   ``max_t max_displacement < 0.1 H`` (measured 1e-4 H).

Bisection: the upper end is the integrator's accepted bound (``max_cfl``: 2.0 for rk4, 1.0 for
symplectic) and is probed first; stable there means ``max_stable_cfl`` = the bound
(``at_bound`` = 1; the true limit is at or above it). Otherwise the lower end ``cfl_min``
(default 0.2) is probed; unstable there means ``max_stable_cfl = NaN`` with that probe's
reason. Otherwise the interval [stable, unstable] is halved until it is at most ``tol``
(default 0.05) wide; ``max_stable_cfl`` is its stable end and ``first_unstable_cfl`` its
unstable end, so the threshold lies in (max_stable_cfl, first_unstable_cfl] when stability is
monotone in the CFL. Every probe (CFL, stable, reason, run time, dt / (cfl h / c0)) is kept in
the dataset, so non-monotone cases can be seen. The solver places outputs on steps (it shrinks
dt to ``t_end / (n_outputs * steps_per_output)``), so a probe lowers ``n_outputs`` until every
output interval holds at least 20 acoustic steps (dt within 5 % of ``cfl h / c0``; a short
Taylor-Green probe at CFL 2 then has only its final output, where criteria 2 and 3 are checked;
the blow-up check of criterion 1 runs after every step). ``dt_ratio`` < 1 means another time-step
limit (viscous ``0.125 h^2/nu`` or body force ``0.25 sqrt(h/|f|)``) binds and the CFL number
does not set the step.

What the numbers mean (measured, see the issue-6 report): a finite run detects growth only
above some rate, so a weakly unstable combination gets a limit that falls with ``t_end``. The
symplectic integrator advances (u, rho) of the continuity schemes (2, 4, 4bis, 5) by the
explicit midpoint rule, whose amplification on the imaginary axis is ``|R|^2 = 1 + z^4/4 > 1``
at every CFL: its limit on the hydrostatic column (scheme 5, no viscosity) is 0.75, 0.55,
0.45, 0.35 for t_end 1.5, 3, 6, 12 (about ``t_end^(-1/3)``, as the growth rate ~ cfl^3
predicts), while scheme 3 (density from positions: true position Verlet) stays stable at the
bound 1.0 for every t_end.

Note for the hydrostatic column: its viscosity is mu = 0, so ``mg`` and ``morris`` there are
the viscous loop compiled in with zero coefficient (same physics as ``none``); only
``artificial`` (alpha 0.1) adds dissipation.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from solver import registry
from solver.physics import SCHEMES
from sphverify.cases import builtin_cases, load_case
from sphverify.cases.base import checked_setup
from sphverify.config import DIFFUSION_CHOICES, VISCOSITY_CHOICES, ConfigError, RunConfig
from sphverify.io import atomic_savefig, write_dataset
from sphverify.provenance import provenance
from sphverify.runner import run_case

INTEGRATORS = {name: e.cls for name, e in registry.integrators.items()}  # the registry's, by name
CLI_NAME = "stability"

ENERGY_FRACTION = 0.05
DEFAULT_TOL = 0.05
DEFAULT_CFL_MIN = 0.2
MIN_TOL, MAX_TOL = 1e-3, 0.5  # accepted --tol (see cli_main)
DEFAULT_CASES = ("taylor-green", "oscillating-drop", "hydrostatic")
MIN_STEPS_PER_OUTPUT = 20
NOT_APPLICABLE = "n/a (diffusion is defined for schemes 2 and 5 only)"


@dataclass(frozen=True)
class StabilityCase:
    """How one case is probed: its run options and the stability criteria."""

    options: dict
    energy_scale: str  # "kinetic" (E_k(0)) or "hydrostatic" (rho0 g H^2 W / 2)
    metric: str  # a time series (its max over time is used) or a scalar summary
    metric_bound: float  # stable needs metric < bound (in the metric's units)
    energy_fraction: float = ENERGY_FRACTION
    note: str = ""
    # the metric of the configurations that have no ``metric`` (a viscous drop has no exact
    # solution: its error against the viscous model, the case's workprecision_metric_fallback)
    metric_fallback: str = ""


def _case_settings() -> dict:
    """The probe of every built-in case that declares one (``Case.stability_probe``: small
    resolution and short t_end, so one probe costs ~0.1-1 s)."""
    out = {}
    for name in builtin_cases():
        case = load_case(name)
        probe = getattr(case, "stability_probe", None)
        if probe:
            fallback = probe.get("metric_fallback", getattr(case, "workprecision_metric_fallback", "") or "")
            out[name] = StabilityCase(**{**probe, "metric_fallback": fallback})
    return out


CASE_SETTINGS = _case_settings()

# a few seconds: Taylor-Green (stable at both bounds) and the hydrostatic column, where the
# symplectic integrator's limit falls inside its bound, so the bisection runs
QUICK = dict(cases=("taylor-green", "hydrostatic"), schemes=("5",), integrators=("rk4", "symplectic"),
             viscosities=("mg",), diffusions=("none",), tol=0.1)


# --------------------------------------------------------------------------------------------
# Bisection


@dataclass
class BisectionResult:
    max_stable: float  # NaN when even the lower end is unstable
    first_unstable: float  # NaN when the upper end is stable
    reason: str  # the reason of the probe at first_unstable ("" when stable at the bound)
    at_bound: bool
    probes: list = field(default_factory=list)  # (cfl, stable, reason, info) in probe order


def bisect_max_stable(predicate, lo: float, hi: float, tol: float = DEFAULT_TOL) -> BisectionResult:
    """Largest ``x`` in ``[lo, hi]`` with ``predicate(x)`` stable, to within ``tol``.

    ``predicate(x) -> (stable: bool, reason: str, info: dict)``. Probes ``hi`` first (stable:
    return ``hi``), then ``lo`` (unstable: return NaN and its reason), then halves the interval
    between the largest stable and the smallest unstable value until it is at most ``tol``
    wide; assumes stability is monotone (stable below a threshold, unstable above)."""
    if not (0 < lo <= hi) or not tol > 0:
        raise ValueError(f"bisection: need 0 < lo <= hi and tol > 0, got lo={lo}, hi={hi}, tol={tol}")
    probes = []

    def probe(x):
        ok, reason, info = predicate(x)
        probes.append((float(x), bool(ok), str(reason), dict(info or {})))
        return ok, reason

    ok, reason = probe(hi)
    if ok:
        return BisectionResult(hi, math.nan, "", True, probes)
    if lo == hi:
        return BisectionResult(math.nan, hi, reason, False, probes)
    bad, bad_reason = hi, reason
    ok, reason = probe(lo)
    if not ok:
        return BisectionResult(math.nan, lo, reason, False, probes)
    good = lo
    while bad - good > tol * (1 + 1e-9):
        mid = 0.5 * (good + bad)
        ok, reason = probe(mid)
        if ok:
            good = mid
        else:
            bad, bad_reason = mid, reason
    return BisectionResult(good, bad, bad_reason, False, probes)


# --------------------------------------------------------------------------------------------
# One probe


def energy_scale(ds: xr.Dataset, case_name: str, setting: StabilityCase, config) -> float:
    if setting.energy_scale == "kinetic":
        return float(ds.kinetic_energy.values[0])
    if setting.energy_scale == "hydrostatic":
        return 0.5 * 1.0 * config.gravity * config.depth**2 * config.width  # rho0 = 1
    raise ValueError(f"unknown energy scale {setting.energy_scale!r}")


def judge(ds: xr.Dataset, setting: StabilityCase, scale: float, t_end: float) -> tuple[bool, str]:
    """Apply the three criteria of the module docstring to a run's dataset."""
    if ds.attrs.get("status") != "ok":
        f = json.loads(ds.attrs.get("failure") or "{}")
        if f:
            return False, (f"blow-up: {f.get('quantity')} {f.get('reason')} ({f.get('quantity')} = "
                           f"{f.get('value', math.nan):.3g}, step {f.get('step')}, t = {f.get('time', math.nan):.3g})")
        return False, f"blow-up: status {ds.attrs.get('status')!r}"
    times = ds.time.values
    if len(times) == 0 or not abs(times[-1] - t_end) <= 1e-9 * max(1.0, t_end):
        return False, f"did not reach t_end (last output {times[-1] if len(times) else 'none'})"
    res = np.abs(ds.energy_balance_residual.values)
    worst = float(np.max(res)) if np.all(np.isfinite(res)) else math.inf
    if not worst <= setting.energy_fraction * scale:
        return False, (f"energy: max|residual| = {worst / scale:.3g} E_scale > {setting.energy_fraction:g} "
                       f"(E_scale {scale:.3g})")
    metric = setting.metric if setting.metric in ds else setting.metric_fallback
    if metric not in ds:  # neither computed for this configuration: a bug of the case's probe
        raise KeyError(f"stability metric {setting.metric!r} (or {setting.metric_fallback or 'no fallback'}) "
                       f"is not among the run's variables")
    m = ds[metric].values
    value = float(np.max(m)) if np.all(np.isfinite(m)) else math.inf
    if not value < setting.metric_bound:
        return False, f"metric: {metric} = {value:.3g} >= {setting.metric_bound:g}"
    return True, ""


def probe_run(case, options: dict, setting: StabilityCase):
    """Run once and judge it: ``(stable, reason, info)``. Exceptions other than a bad
    configuration count as unstable (a state going bad can fail inside the solver)."""
    cfg = RunConfig.build(case, **options)  # a ConfigError is the caller's mistake: propagate
    # outputs fall on steps, so the solver shrinks dt to t_end / (n_outputs * steps_per_output):
    # keep >= MIN_STEPS_PER_OUTPUT steps per output so that dt stays within 5 % of cfl h / c0
    setup = checked_setup(case, cfg)
    n_acoustic = math.ceil(cfg.t_end / (cfg.resolved()["cfl"] * setup.h / setup.c0))
    n_out = max(1, min(cfg.n_outputs, n_acoustic // MIN_STEPS_PER_OUTPUT))
    if n_out != cfg.n_outputs:
        cfg = cfg.replace(case, n_outputs=n_out)
    t0 = time.perf_counter()
    try:
        ds = run_case(case, cfg)
    except ConfigError:
        raise
    except Exception as e:  # noqa: BLE001
        return False, f"exception: {type(e).__name__}: {e}", {"run_time_s": time.perf_counter() - t0,
                                                              "dt_ratio": math.nan}
    scale = energy_scale(ds, case.name, setting, cfg)
    ok, reason = judge(ds, setting, scale, cfg.t_end)
    acoustic_dt = cfg.resolved()["cfl"] * ds.attrs["h"] / ds.attrs["c0"]
    return ok, reason, {"run_time_s": float(ds.attrs["run_time_s"]), "dt_ratio": float(ds.attrs["dt"]) / acoustic_dt,
                        "n_outputs": n_out, "threads": int(ds.attrs["threads"])}


# --------------------------------------------------------------------------------------------
# The study


def combinations(schemes, integrators, viscosities, diffusions):
    """Every (scheme, integrator, viscosity, diffusion) to probe: diffusion other than none
    only for the schemes that support it."""
    for s, i, v, d in itertools.product(schemes, integrators, viscosities, diffusions):
        if d != "none" and not SCHEMES[s].supports_diffusion:
            continue
        yield s, i, v, d


def _check_lists(schemes, integrators, viscosities, diffusions, cases):
    for name, values, allowed in (("schemes", schemes, tuple(SCHEMES)), ("integrators", integrators, tuple(INTEGRATORS)),
                                  ("viscosities", viscosities, VISCOSITY_CHOICES),
                                  ("diffusions", diffusions, DIFFUSION_CHOICES), ("cases", cases, tuple(CASE_SETTINGS))):
        if not values:
            raise ConfigError(f"--{name}: give at least one value")
        bad = [v for v in values if v not in allowed]
        if bad:
            raise ConfigError(f"--{name}: {', '.join(map(str, bad))} not accepted; one of {', '.join(allowed)}")


def run_stability(cases=DEFAULT_CASES, schemes=tuple(SCHEMES), integrators=tuple(INTEGRATORS),
                  viscosities=VISCOSITY_CHOICES, diffusions=DIFFUSION_CHOICES, tol=DEFAULT_TOL,
                  cfl_min=DEFAULT_CFL_MIN, case_options=None, out=None, progress=print,
                  settings=None) -> xr.Dataset:
    """The stability study as a dataset (dims case, scheme, integrator, viscosity, diffusion;
    ``probe`` for the per-probe records). ``case_options`` = {case: {option: value}} overrides
    the probe settings; ``out`` (a path) is rewritten atomically after every case, so an
    interrupted study keeps what it finished."""
    cases, schemes, integrators = tuple(cases), tuple(map(str, schemes)), tuple(integrators)
    viscosities, diffusions = tuple(viscosities), tuple(diffusions)
    _check_lists(schemes, integrators, viscosities, diffusions, cases)
    settings = dict(settings or CASE_SETTINGS)
    for c, extra in (case_options or {}).items():
        s = settings[c]
        settings[c] = StabilityCase({**s.options, **extra}, s.energy_scale, s.metric, s.metric_bound,
                                    s.energy_fraction, s.note, s.metric_fallback)
    combos = list(combinations(schemes, integrators, viscosities, diffusions))
    hi_max = max(INTEGRATORS[i].max_cfl for i in integrators)
    max_probes = 2 + max(0, math.ceil(math.log2(max(hi_max - cfl_min, tol) / tol)) + 1)
    shape = (len(cases), len(schemes), len(integrators), len(viscosities), len(diffusions))
    best = np.full(shape, np.nan)
    first_bad = np.full(shape, np.nan)
    at_bound = np.zeros(shape, np.int8)
    applicable = np.zeros(shape, np.int8)
    reason = np.full(shape, NOT_APPLICABLE, dtype=object)
    n_probes = np.zeros(shape, np.int32)
    p_cfl = np.full(shape + (max_probes,), np.nan)
    p_stable = np.full(shape + (max_probes,), -1, np.int8)
    p_time = np.full(shape + (max_probes,), np.nan)
    p_ratio = np.full(shape + (max_probes,), np.nan)
    p_nout = np.full(shape + (max_probes,), -1, np.int32)
    p_reason = np.full(shape + (max_probes,), "", dtype=object)

    def dataset():
        dims = ("case", "scheme", "integrator", "viscosity", "diffusion")
        pd_ = dims + ("probe",)
        ds = xr.Dataset(
            {
                "max_stable_cfl": (dims, best.copy(), {"long_name": "largest CFL found stable (NaN: none in range)"}),
                "first_unstable_cfl": (dims, first_bad.copy(), {"long_name": "smallest CFL found unstable (NaN: stable at the bound)"}),
                "failure_reason": (dims, reason.astype(str), {"long_name": "why the run at first_unstable_cfl is unstable"}),
                "at_bound": (dims, at_bound.copy(), {"long_name": "1: stable at the integrator's accepted bound"}),
                "applicable": (dims, applicable.copy(), {"long_name": "1: combination defined and probed"}),
                "n_probes": (dims, n_probes.copy()),
                "probe_cfl": (pd_, p_cfl.copy()),
                "probe_stable": (pd_, p_stable.copy(), {"long_name": "1 stable, 0 unstable, -1 no probe"}),
                "probe_reason": (pd_, p_reason.astype(str)),
                "probe_run_time_s": (pd_, p_time.copy()),
                "probe_dt_ratio": (pd_, p_ratio.copy(), {"long_name": "dt / (cfl h / c0); < 0.95: another limit binds"}),
                "probe_n_outputs": (pd_, p_nout.copy(), {"long_name": "output intervals of the probe run (-1: none)"}),
                "cfl_bound": (("integrator",), [INTEGRATORS[i].max_cfl for i in integrators]),
            },
            coords={"case": list(cases), "scheme": list(schemes), "integrator": list(integrators),
                    "viscosity": list(viscosities), "diffusion": list(diffusions), "probe": np.arange(max_probes)},
        )
        ds.attrs.update(
            tolerance=float(tol), cfl_min=float(cfl_min), energy_fraction=ENERGY_FRACTION,
            definition=("stable: status ok at t_end; max|energy_balance_residual| <= energy_fraction * E_scale; "
                        "case metric below its bound (see criteria)"),
            criteria=json.dumps({c: {"options": settings[c].options, "energy_scale": settings[c].energy_scale,
                                     "energy_fraction": settings[c].energy_fraction, "metric": settings[c].metric,
                                     "metric_bound": settings[c].metric_bound, "note": settings[c].note,
                                     "metric_fallback": settings[c].metric_fallback}
                                 for c in cases}, sort_keys=True),
            thread_policy="solver.threads.threads_for per probe (threads: the most any probe used)",
            **provenance(max(threads_used)),
        )
        return ds

    threads_used = [1]
    t_study = time.perf_counter()
    for a, cname in enumerate(cases):
        case = load_case(cname)
        setting = settings[cname]
        for s, i, v, d in combos:
            idx = (a, schemes.index(s), integrators.index(i), viscosities.index(v), diffusions.index(d))
            # threads: the thread policy per probe (the numbers do not depend on it)
            base = {**setting.options, "scheme": s, "integrator": i, "viscosity": v, "diffusion": d}

            def predicate(cfl, base=base):
                return probe_run(case, {**base, "cfl": cfl}, setting)

            hi = INTEGRATORS[i].max_cfl
            r = bisect_max_stable(predicate, min(cfl_min, hi), hi, tol)
            applicable[idx] = 1
            best[idx], first_bad[idx], at_bound[idx] = r.max_stable, r.first_unstable, int(r.at_bound)
            reason[idx] = r.reason
            n_probes[idx] = len(r.probes)
            for k, (x, ok, why, info) in enumerate(r.probes[:max_probes]):
                p_cfl[idx + (k,)], p_stable[idx + (k,)], p_reason[idx + (k,)] = x, int(ok), why
                p_time[idx + (k,)], p_ratio[idx + (k,)] = info.get("run_time_s", np.nan), info.get("dt_ratio", np.nan)
                p_nout[idx + (k,)] = info.get("n_outputs", -1)
                threads_used.append(info.get("threads", 1))
            if progress:
                shown = f">= {hi:g} (bound)" if r.at_bound else (f"{r.max_stable:.3f}" if math.isfinite(r.max_stable) else "NaN")
                progress(f"{cname:16s} scheme {s:4s} {i:10s} {v:10s} {d:18s} max stable CFL {shown:16s}"
                         f" {len(r.probes)} probes" + (f"  [{r.reason}]" if r.reason else ""))
        if out is not None:
            write_dataset(dataset(), out)
    ds = dataset()
    ds.attrs["study_time_s"] = time.perf_counter() - t_study
    if out is not None:
        write_dataset(ds, out)
    return ds


# --------------------------------------------------------------------------------------------
# Report


def _row_labels(ds):
    rows = []
    for s in ds.scheme.values:
        for d in ds.diffusion.values:
            if bool(ds.applicable.sel(scheme=s, diffusion=d).any()):
                rows.append((str(s), str(d)))
    return rows


def table(ds: xr.Dataset) -> str:
    """Max stable CFL per combination as text (">=" at the integrator's bound)."""
    lines = []
    cols = [(i, v) for i in ds.integrator.values for v in ds.viscosity.values]
    for c in ds.case.values:
        lines.append(f"{c}")
        lines.append(f"  {'scheme/diffusion':24s}" + "".join(f"{i[:4] + '/' + v:>16s}" for i, v in cols))
        for s, d in _row_labels(ds.sel(case=c)):
            cells = []
            for i, v in cols:
                x = ds.sel(case=c, scheme=s, diffusion=d, integrator=i, viscosity=v)
                if not int(x.applicable):
                    cells.append("-")
                elif int(x.at_bound):
                    cells.append(f">={float(x.max_stable_cfl):g}")
                elif math.isnan(float(x.max_stable_cfl)):
                    cells.append("NaN")
                else:
                    cells.append(f"{float(x.max_stable_cfl):.3f}")
            lines.append(f"  {s + ' / ' + d:24s}" + "".join(f"{c_:>16s}" for c_ in cells))
    return "\n".join(lines)


def plot_stability(ds: xr.Dataset, path) -> None:
    """Heat map per case: rows scheme/diffusion, columns integrator/viscosity, colour the max
    stable CFL, annotated (">=" stable at the integrator's bound, "x" none in range)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(ds.case.values)
    cols = [(str(i), str(v)) for i in ds.integrator.values for v in ds.viscosity.values]
    rows = _row_labels(ds)
    vmax = float(ds.cfl_bound.max())
    fig, axes = plt.subplots(1, len(cases), figsize=(1.0 + 0.9 * len(cols) * len(cases), 1.2 + 0.42 * len(rows)),
                             squeeze=False, constrained_layout=True)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
    im = None
    for ax, c in zip(axes[0], cases):
        grid = np.full((len(rows), len(cols)), np.nan)
        for r, (s, d) in enumerate(rows):
            for k, (i, v) in enumerate(cols):
                x = ds.sel(case=c, scheme=s, diffusion=d, integrator=i, viscosity=v)
                grid[r, k] = float(x.max_stable_cfl)
                if not int(x.applicable):
                    text = ""
                elif int(x.at_bound):
                    text = f"≥{grid[r, k]:g}"
                elif math.isnan(grid[r, k]):
                    text = "x"
                else:
                    text = f"{grid[r, k]:.2f}"
                ax.text(k, r, text, ha="center", va="center", fontsize=7,
                        color="k" if (math.isfinite(grid[r, k]) and grid[r, k] > 0.6 * vmax) or not math.isfinite(grid[r, k]) else "w")
        im = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=vmax, aspect="auto")
        ax.set_xticks(range(len(cols)), [f"{i}\n{v}" for i, v in cols], fontsize=7)
        ax.set_yticks(range(len(rows)), [f"{s} / {d}" if d != "none" else s for s, d in rows], fontsize=7)
        ax.set_title(c, fontsize=9)
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label="max stable CFL (grey x: unstable at cfl_min)")
    fig.suptitle(f"largest stable CFL (bisection tol {ds.attrs.get('tolerance', math.nan):g}; ≥: stable at the "
                 "integrator's bound)", fontsize=9)
    from pathlib import Path

    path = Path(path)
    atomic_savefig(fig, path, dpi=130)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# CLI


def cli_main(argv: list[str]) -> int:
    """``sphverify stability --out FILE.nc [--figure FILE.png] [--quick] [lists...]``."""
    p = argparse.ArgumentParser(prog="sphverify stability",
                                description="Largest stable CFL by bisection per scheme x integrator x viscosity x diffusion.")
    p.add_argument("--out", required=True, help="output netCDF file (written atomically, after every case)")
    p.add_argument("--figure", help="heat-map PNG")
    p.add_argument("--quick", action="store_true",
                   help="Taylor-Green and hydrostatic, scheme 5, MG, no diffusion, both integrators, tol 0.1 (seconds)")
    p.add_argument("--cases", nargs="+", default=None, help=f"default: {' '.join(DEFAULT_CASES)}")
    p.add_argument("--schemes", nargs="+", default=None, help="default: all")
    p.add_argument("--integrators", nargs="+", default=None, help="default: rk4 symplectic")
    p.add_argument("--viscosities", nargs="+", default=None, help=f"default: {' '.join(VISCOSITY_CHOICES)}")
    p.add_argument("--diffusions", nargs="+", default=None,
                   help=f"default: {' '.join(DIFFUSION_CHOICES)} (other than none: schemes 2, 5 only)")
    p.add_argument("--tol", type=float, default=None, help=f"bisection tolerance in CFL (default {DEFAULT_TOL})")
    p.add_argument("--cfl-min", type=float, default=DEFAULT_CFL_MIN, help=f"lower CFL, assumed stable (default {DEFAULT_CFL_MIN})")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    kw = dict(QUICK) if a.quick else {}
    for name in ("cases", "schemes", "integrators", "viscosities", "diffusions", "tol"):
        if getattr(a, name) is not None:
            kw[name] = getattr(a, name)
    # tol: each halving is one probe run per combination; 1e-3 is 11 probes over the widest
    # bracket (0.2 .. 2.0) and finer than the CFL's dependence on the probe resolution; above
    # 0.5 the bracket is not bisected at all
    if a.tol is not None and not (math.isfinite(a.tol) and MIN_TOL <= a.tol <= MAX_TOL):
        raise ConfigError(f"--tol: {a.tol!r} is out of range; must be in [{MIN_TOL:g}, {MAX_TOL:g}] (CFL units)")
    max_cfl = max(i.max_cfl for i in INTEGRATORS.values())
    if not (math.isfinite(a.cfl_min) and 0 < a.cfl_min < max_cfl):
        raise ConfigError(f"--cfl-min: {a.cfl_min!r} is out of range; must be in (0, {max_cfl:g})")
    ds = run_stability(**kw, cfl_min=a.cfl_min, out=a.out, progress=None if a.quiet else print)
    if a.figure:
        plot_stability(ds, a.figure)
    print(table(ds))
    print(f"written {a.out}" + (f" and {a.figure}" if a.figure else "") + f" ({ds.attrs['study_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
