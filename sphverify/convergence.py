"""Convergence analysis of a study's combined dataset (sphverify.sweep): observed orders per
line, saturation floors, Richardson extrapolation, work-precision and its Pareto front.

Definitions (all used by the functions below):

- *Spacing.* Against ``resolution`` (particles per unit length) the spacing is
  ``x = 1 / resolution`` (dx in units of the case's length; at fixed h/dx the smoothing length
  is proportional to it, so the order against h is the same); against any other parameter the
  spacing is the parameter itself.
- *Line.* The runs that differ only in the ``against`` parameter (one line per value of every
  other swept axis, e.g. one per h/dx).
- *Observed order.* The least-squares slope ``p`` of ``log e = log C + p log x`` over the
  points used. *Local order* of two neighbouring points: ``log(e_i / e_j) / log(x_i / x_j)``.
- *Asymptotic range.* Explicit (``fit_range = (lo, hi)``, inclusive, in units of the
  ``against`` parameter), or detected: (1) the *saturated tail* is dropped, (2) coarse points
  are dropped while the local order of the coarsest remaining segment differs from the next
  one by more than ``order_tolerance`` (keeping at least ``min_points``); (1)-(2) repeat with
  the new fitted order until the points used no longer change. Comparing *neighbouring*
  local orders is conservative: it never drops the coarse points of a line bent only at its
  fine end by a floor, but it also keeps a slow pre-asymptotic drift smaller than the
  tolerance per segment; give ``fit_range`` then.
- *Saturation floor.* Sort the line coarse to fine. The saturated tail is the longest run of
  finest segments whose local orders are all below ``floor_fraction`` (default 0.5) times the
  fitted order (or ``expected_order`` when given); its points from the second on are
  *saturated*. ``floor`` is the median error of the saturated points (the level the line
  levels off at), ``floor_onset`` the ``against`` value of the first saturated point. A line
  without such a tail has ``saturated = False`` and NaN floor.
- *Floor model.* A fixed-h/dx line has a resolution-independent part of the error (the
  ``(dx/h)^beta`` term of Quinlan et al. 2006), so ``e = C x^p + F`` is fitted too (nonlinear
  least squares on ``log e``, ``F >= 0``, at least 4 points): ``order_floor_model`` and
  ``floor_model`` in the table. Exact for data of that form, where the power-law fit of the
  detected range is biased low by the floor.
- *Richardson* (no exact solution; Celik et al. 2008, J. Fluids Eng. 130, 078001): three runs
  fine (1), medium (2), coarse (3), ratios ``r21 = h2/h1``, ``r32 = h3/h2``,
  ``e21 = f2 - f1``, ``e32 = f3 - f2``. Order ``p = |ln|e32/e21| + q(p)| / ln r21`` with
  ``q(p) = ln((r21^p - s)/(r32^p - s))``, ``s = sign(e32/e21)`` (fixed-point iteration; for a
  constant ratio r, ``q = 0`` and ``p = ln((f3 - f2)/(f2 - f1)) / ln r``). Extrapolated value
  ``(r21^p f1 - f2)/(r21^p - 1)``; ``gci_fine = 1.25 |(f1 - f2)/f1| / (r21^p - 1)`` (relative,
  Roache's safety factor for three grids). ``R = e21/e32`` in (0, 1) is monotone convergence;
  only then are the extrapolation and GCI given (NaN otherwise, flagged in ``convergence``).
- *Refinement path.* The runs a fit uses: fixed values of the other axes (``where``) and,
  optionally, an h/dx law ``hdx = coefficient * (resolution / reference)^exponent`` (the path
  ``h ~ dx^(1 - exponent)`` of Quinlan et al. 2006, along which the dx/h floor vanishes as
  dx -> 0). Without declared paths, every line (one per value of the other axes) is a path.
- *Verdict.* Every fit of a path gets one: INCONCLUSIVE when fewer than ``MIN_VERDICT_POINTS``
  points are in the fitted range, when they span less than ``MIN_VERDICT_SPAN`` in resolution,
  when the error does not fall from the coarsest to the finest of them, or when no expected
  order is declared; else PASS when the observed order is at least ``min_order`` (default
  ``expected_order - order_tolerance``) and FAIL otherwise.
- *Work-precision.* Error against cost of every ok run, by default ``run_time_s`` (wall-clock
  time of the time loop: ``wall_time_s`` also holds Numba's compilation or cache load, which
  falls on whichever run a process does first and would make it look expensive); a run is on
  the *Pareto front* when no other run is at most as expensive and at most as inaccurate and
  strictly better in one of the two.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import xarray as xr

from sphverify.config import ConfigError
from sphverify.frontier import pareto_front

DEFAULT_ORDER_TOLERANCE = 0.2  # in order units: SPH lines scatter by ~0.1 in the asymptotic range
DEFAULT_FLOOR_FRACTION = 0.5
DEFAULT_MIN_POINTS = 3
GCI_SAFETY_FACTOR = 1.25  # Roache (1998), three or more grids
MAX_DETECTION_PASSES = 20
MIN_VERDICT_POINTS = 3  # a slope from two points cannot tell an order from a bend
MIN_VERDICT_SPAN = 2.0  # finest / coarsest resolution of the fitted points
HDX_LAW_RTOL = 1e-3  # a run is on an h/dx law when its hdx is within this of the law (rounded values)
PASS, FAIL, INCONCLUSIVE = "PASS", "FAIL", "INCONCLUSIVE"
GROWTH_ORDER = -0.8  # a local order below this is growth like 1/h (order -1 within the order tolerance)
DIAGNOSTIC = "DIAGNOSTIC"  # a fit a claim shows without judging it (counted nowhere)
# metric kinds (declared by each case): an error has exact value 0 and a ratio exact value 1,
# so Richardson extrapolation (which estimates an unknown exact value) is not applied to them
METRIC_KINDS = ("error", "ratio", "quantity")


# --------------------------------------------------------------------------------------------
# Per-line fits on plain arrays


def local_orders(x, e) -> np.ndarray:
    """Local orders ``log(e_i/e_{i+1}) / log(x_i/x_{i+1})`` of consecutive points."""
    x, e = np.asarray(x, float), np.asarray(e, float)
    return np.log(e[:-1] / e[1:]) / np.log(x[:-1] / x[1:])


def fit_power_law(x, e) -> tuple[float, float]:
    """Least-squares ``(p, C)`` of ``log e = log C + p log x``."""
    x, e = np.asarray(x, float), np.asarray(e, float)
    if x.size < 2:
        return math.nan, math.nan
    p, log_c = np.polyfit(np.log(x), np.log(e), 1)
    return float(p), float(math.exp(log_c))


@dataclass
class OrderFit:
    """An observed order and the points behind it (arrays sorted coarse to fine)."""

    order: float
    constant: float
    x: np.ndarray
    error: np.ndarray
    values: np.ndarray  # the range values (e.g. resolutions) of the points, same order
    used: np.ndarray  # bool mask: the points of the fit
    local_orders: np.ndarray
    saturated: np.ndarray  # bool mask: points in the saturated tail
    floor: float = math.nan
    floor_index: int | None = None  # index of the first saturated point
    detected: bool = True  # False when the range was given explicitly
    notes: list = field(default_factory=list)


def fit_power_law_with_floor(x, e) -> tuple[float, float, float]:
    """Least-squares ``(p, C, F)`` of ``e = C x^p + F`` with ``F >= 0`` on log errors (each
    point weighs by its relative misfit, as in the log-log fit); NaNs with fewer than 4 points."""
    from scipy.optimize import least_squares

    x, e = np.asarray(x, float), np.asarray(e, float)
    if x.size < 4:
        return math.nan, math.nan, math.nan
    p0, c0 = fit_power_law(x, e)
    if not p0 > 0:
        return math.nan, math.nan, math.nan
    f0 = 0.5 * float(e.min())
    lx, le = np.log(x), np.log(e)

    def residual(theta):
        log_c, p, floor = theta
        return np.log(np.exp(log_c + p * lx) + floor) - le

    sol = least_squares(residual, [math.log(c0), p0, f0], bounds=([-np.inf, 0.0, 0.0], [np.inf, np.inf, np.inf]),
                        x_scale=[1.0, 1.0, f0], xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=10000)
    log_c, p, floor = sol.x
    return float(p), float(math.exp(log_c)), float(floor)


def saturated_tail(lo: np.ndarray, reference_order: float, floor_fraction: float) -> int:
    """Index of the first segment of the longest run of finest segments with local order
    below ``floor_fraction * reference_order`` (``len(lo)`` when there is none)."""
    k = len(lo)
    while k > 0 and lo[k - 1] < floor_fraction * reference_order:
        k -= 1
    return k


def drop_preasymptotic(lo: np.ndarray, n_points: int, tolerance: float, min_points: int) -> int:
    """Number of coarse points to drop: while the coarsest remaining segment's local order
    differs from the next segment's by more than ``tolerance`` and more than ``min_points``
    points remain."""
    start = 0
    while n_points - start > max(min_points, 2) and abs(lo[start] - lo[start + 1]) > tolerance:
        start += 1
    return start


def observed_order(x, e, fit_range=None, order_tolerance=DEFAULT_ORDER_TOLERANCE,
                   floor_fraction=DEFAULT_FLOOR_FRACTION, min_points=DEFAULT_MIN_POINTS,
                   expected_order=None, range_values=None) -> OrderFit:
    """The observed order of errors ``e`` at spacings ``x`` (module docstring). ``fit_range``
    selects the points whose ``range_values`` (default ``x``; the sweep passes the resolution)
    lie in ``[lo, hi]``; otherwise the asymptotic range is detected. Non-finite and
    non-positive errors are ignored."""
    x, e = np.asarray(x, float), np.asarray(e, float)
    rv = x if range_values is None else np.asarray(range_values, float)
    keep = np.isfinite(x) & np.isfinite(e) & (e > 0) & (x > 0)
    order = np.argsort(-x[keep], kind="stable")  # coarse (large spacing) first
    x, e, rv = x[keep][order], e[keep][order], rv[keep][order]
    lo = local_orders(x, e)
    n = x.size
    fit = OrderFit(math.nan, math.nan, x, e, rv, np.zeros(n, bool), lo, np.zeros(n, bool))
    if n < 2:
        fit.notes.append("fewer than 2 valid points")
        return fit
    if fit_range is not None:
        a, b = fit_range
        fit.used = (rv >= a) & (rv <= b)
        fit.detected = False
        fit.order, fit.constant = fit_power_law(x[fit.used], e[fit.used])
        _mark_floor(fit, expected_order or fit.order, floor_fraction)
        return fit

    reference = expected_order if expected_order is not None else fit_power_law(x, e)[0]
    used = None
    for _ in range(MAX_DETECTION_PASSES):
        # points [0, end) are not in the saturated tail, [start, end) not pre-asymptotic either
        end = (saturated_tail(lo, reference, floor_fraction) if reference > 0 else len(lo)) + 1
        start = drop_preasymptotic(lo[:end - 1], end, order_tolerance, min_points)
        new_used = np.zeros(n, bool)
        new_used[start:end] = True
        if new_used.sum() < 2:  # everything saturated: fit what there is rather than nothing
            new_used[:] = True
        if used is not None and np.array_equal(new_used, used):
            break
        used = new_used
        fit.order, fit.constant = fit_power_law(x[used], e[used])
        if expected_order is None:
            reference = fit.order
    if not fit.order > 0:
        fit.notes.append("error does not decrease with spacing")
    fit.used = used
    _mark_floor(fit, expected_order or fit.order, floor_fraction)
    return fit


def _mark_floor(fit: OrderFit, reference: float, floor_fraction: float):
    """Fill the saturation fields of ``fit`` from its local orders and a reference order."""
    if not (reference > 0) or len(fit.local_orders) == 0:
        return
    k = saturated_tail(fit.local_orders, reference, floor_fraction)
    if k < len(fit.local_orders):
        fit.saturated[k + 1:] = True
        fit.floor_index = k + 1
        fit.floor = float(np.median(fit.error[k + 1:]))


def spacing(against: str, values) -> np.ndarray:
    """The spacing of a parameter's values: 1/resolution for ``resolution``, else the values."""
    values = np.asarray(values, float)
    return 1.0 / values if against == "resolution" else values


def fit_verdict(fit: OrderFit, expected_order=None, min_order=None,
                order_tolerance=DEFAULT_ORDER_TOLERANCE, max_distance=None) -> tuple[str, str]:
    """(verdict, reason) of an observed-order fit (module docstring, *Verdict*). With
    ``max_distance`` (a claim's accuracy floor: the error no refinement of this study removes,
    e.g. O(Ma^2)), an error that does not fall is judged: INCONCLUSIVE when its finest value is
    within ``max_distance`` (converged to the claim's accuracy), FAIL when it is not."""
    used = fit.used
    n = int(used.sum())
    if n < MIN_VERDICT_POINTS:
        return INCONCLUSIVE, f"{n} point(s) in the fitted range; a verdict needs >= {MIN_VERDICT_POINTS}"
    res = fit.values[used]
    ratio = float(res.max() / res.min()) if np.all(res > 0) else math.nan
    if fit.x[used].size and not (ratio >= MIN_VERDICT_SPAN):
        return INCONCLUSIVE, f"resolution span {ratio:.3g}x < {MIN_VERDICT_SPAN:g}x"
    errors = fit.error[used]  # coarse to fine
    p_need = min_order if min_order is not None else (
        expected_order - order_tolerance if expected_order is not None else None)
    if max_distance is not None and errors[-1] <= max_distance and (
            not errors[-1] < errors[0] or (p_need is not None and fit.order < p_need)):
        return INCONCLUSIVE, (f"error {errors[0]:.3g} -> {errors[-1]:.3g} (order {fit.order:.3g}): within the "
                              f"claim's accuracy {max_distance:.3g}, where no order can be resolved")
    if not errors[-1] < errors[0] and max_distance is not None:
        return FAIL, (f"does not converge: error {errors[0]:.3g} at the coarsest, {errors[-1]:.3g} at the finest "
                      f"(> the claim's accuracy {max_distance:.3g})")
    if not errors[-1] < errors[0]:
        return INCONCLUSIVE, (f"error does not fall ({errors[0]:.3g} at the coarsest, {errors[-1]:.3g} at the "
                              "finest point): a floor (time step, Mach number, dx/h) or instability dominates")
    if expected_order is None and min_order is None:
        return INCONCLUSIVE, "no expected order declared"
    p_min = min_order if min_order is not None else expected_order - order_tolerance
    if fit.order >= p_min:
        return PASS, f"order {fit.order:.3g} >= {p_min:.3g}"
    return FAIL, f"order {fit.order:.3g} < {p_min:.3g}"


def floor_verdict(fit: OrderFit, expected_order: float, floor_fraction=DEFAULT_FLOOR_FRACTION) -> tuple[str, str]:
    """(verdict, reason) of the claim "at fixed h/dx the error stalls at a dx/h floor" on a line
    of at least ``MIN_VERDICT_POINTS`` points: PASS when the finest segment's local order is
    below ``floor_fraction`` times the theory order (the line no longer converges; the floor is
    about the finest error), FAIL when the error grows like 1/h there (local order below
    ``GROWTH_ORDER``: the divergence of forms without zeroth-order consistency, not a floor),
    INCONCLUSIVE while it still converges (the floor lies below the finest error)."""
    n = int(np.isfinite(fit.error).sum())
    if n < MIN_VERDICT_POINTS:
        return INCONCLUSIVE, f"{n} point(s); a verdict needs >= {MIN_VERDICT_POINTS}"
    lo = [float(v) for v in fit.local_orders if np.isfinite(v)]
    shown = ", ".join(f"{v:.2g}" for v in lo)
    last, finest = lo[-1], float(fit.error[-1])
    if last < GROWTH_ORDER and (len(lo) == 1 or lo[-2] < GROWTH_ORDER):
        return FAIL, f"local orders {shown}: the error grows like 1/h (a divergence, not a floor)"
    if last < GROWTH_ORDER:  # fell, then rose at the finest pair: |e| of a signed error passing zero
        return INCONCLUSIVE, (f"local orders {shown}: the error fell, then rose at the finest pair (a sign change "
                              "of the error or its floor: |e| cannot tell them apart)")
    if last < floor_fraction * expected_order:
        return PASS, (f"local orders {shown}: does not converge, stalls at a floor of about {finest:.2g} (finest "
                      f"local order {last:.2g} < {floor_fraction:g} x {expected_order:g})")
    return INCONCLUSIVE, (f"local orders {shown}: still converging, no floor above the finest error {finest:.2g} "
                          "in this range")


@dataclass(frozen=True)
class RefinementPath:
    """A refinement path of a study (module docstring): ``where`` fixes other axes; with
    ``hdx_exponent`` set, hdx follows ``hdx_coefficient * (resolution / hdx_reference)^hdx_exponent``."""

    name: str
    where: tuple = ()  # ((axis, value), ...)
    hdx_coefficient: float | None = None
    hdx_exponent: float | None = None
    hdx_reference: float = 1.0
    resolutions: tuple = ()  # points the sweep adds for this path
    claim: str | None = None  # the id of its claim in sphverify.claims (else the study's)

    @classmethod
    def from_dict(cls, d: dict) -> "RefinementPath":
        law = d.get("hdx_law") or {}
        return cls(name=d["name"], where=tuple(sorted(d.get("where", {}).items())),
                   hdx_coefficient=law.get("coefficient"), hdx_exponent=law.get("exponent"),
                   hdx_reference=float(law.get("reference", 1.0)), resolutions=tuple(d.get("resolutions", ())),
                   claim=d.get("claim"))

    def hdx(self, resolution) -> float:
        """The path's h/dx at ``resolution``, rounded to 4 decimals (it names run files)."""
        return round(self.hdx_coefficient * (float(resolution) / self.hdx_reference) ** self.hdx_exponent, 4)

    def contains(self, point: dict) -> bool:
        for k, v in self.where:
            have = point.get(k)
            if isinstance(v, float) or isinstance(have, float):
                if have is None or not math.isclose(float(have), float(v), rel_tol=1e-9):
                    return False
            elif str(have) != str(v):
                return False
        if self.hdx_exponent is not None:
            law = self.hdx(point["resolution"])
            if not math.isclose(float(point["hdx"]), law, rel_tol=HDX_LAW_RTOL):
                return False
        return True

    def describe(self) -> str:
        parts = [f"{k}={v}" for k, v in self.where]
        if self.hdx_exponent is not None:
            parts.append(f"hdx = {self.hdx_coefficient:g} (resolution/{self.hdx_reference:g})^{self.hdx_exponent:g} "
                         f"(h ~ dx^{1 - self.hdx_exponent:g})")
        return ", ".join(parts) or "all runs"


# --------------------------------------------------------------------------------------------
# On the combined dataset


def metric_values(combined: xr.Dataset, metric: str) -> xr.DataArray:
    """Per-run values of ``metric`` over the study's axes, NaN where the run is not ok.
    ``metric`` is a scalar of the combined dataset (``decay_rate``, ``wall_time_s``,
    ``final_velocity_error_l1``) or a time series name, meaning its final value."""
    if metric in combined and "time" not in combined[metric].dims:
        values = combined[metric]
    elif f"final_{metric}" in combined:
        values = combined[f"final_{metric}"]
    else:
        scalars = sorted(k for k in combined.data_vars if "time" not in combined[k].dims
                         and combined[k].dtype.kind == "f")
        raise ConfigError(f"metric: {metric!r} is not in the dataset; scalars: {', '.join(scalars)}")
    return values.where(combined["status"] == "ok")


def study_axes(combined: xr.Dataset) -> list[str]:
    """The swept axes of a combined dataset (its dimensions other than time)."""
    if combined.attrs.get("axes"):
        return list(json.loads(combined.attrs["axes"]))
    return [d for d in combined["status"].dims]


def default_paths(combined: xr.Dataset, against: str) -> list[RefinementPath]:
    """One path per line: every combination of the other axes' values."""
    axes = study_axes(combined)
    others = [a for a in axes if a != against and a != perturbation_axis(combined)]
    if not others:
        return [RefinementPath(name="all runs")]
    frame = combined["status"].to_dataframe().reset_index()
    frame = frame[frame["status"] != "not_in_study"]
    paths = []
    for key, _ in frame.groupby(others, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        where = tuple(zip(others, (k.item() if hasattr(k, "item") else k for k in key)))
        paths.append(RefinementPath(name=", ".join(f"{k}={v}" for k, v in where), where=where))
    return paths


def study_paths(combined: xr.Dataset, against: str) -> list[RefinementPath]:
    """The study's declared refinement paths, or one per line when it declares none."""
    settings = json.loads(combined.attrs.get("convergence") or "{}")
    declared = settings.get("paths") or []
    return [RefinementPath.from_dict(d) for d in declared] or default_paths(combined, against)


def path_points(combined: xr.Dataset, metric: str, against: str, path: RefinementPath):
    """(against values, metric values) of the runs on ``path`` (NaN where a run is not ok)."""
    axes = study_axes(combined)
    if against not in axes:
        raise ConfigError(f"against: {against!r} is not a swept axis of the study ({', '.join(axes)})")
    combined = nominal_member(combined)  # a perturbation axis: its unperturbed run only
    values = metric_values(combined, metric)
    frame = values.to_dataframe(name="value").reset_index()
    frame = frame[combined["status"].to_dataframe().reset_index()["status"].to_numpy() != "not_in_study"]
    fixed = json.loads(combined.attrs.get("fixed") or "{}")
    rows = [r for r in frame.to_dict("records") if path.contains({**fixed, **r})]
    return (np.array([r[against] for r in rows], float), np.array([r["value"] for r in rows], float))


def convergence_table(combined: xr.Dataset, metric: str, against: str = "resolution", fit_range=None,
                      order_tolerance=DEFAULT_ORDER_TOLERANCE, floor_fraction=DEFAULT_FLOOR_FRACTION,
                      min_points=DEFAULT_MIN_POINTS, expected_order=None, min_order=None,
                      expected_order_source="", paths=None, study_claim=None) -> pd.DataFrame:
    """One row per refinement path (``paths``, default the study's): ``path``, ``order``,
    ``constant``, the ``against`` values ``used`` in the fit, ``span`` (finest/coarsest used),
    ``local_orders`` (coarse to fine), ``saturated``, ``floor``, ``floor_onset``, whether the range
    was ``detected``, the floor model, ``expected_order``, ``min_order``, ``source``, ``verdict``
    and ``reason`` (module docstring)."""
    from sphverify.claims import claim as registry_claim

    rows = []
    paths = study_paths(combined, against) if paths is None else paths
    for path in paths:
        a, v = path_points(combined, metric, against, path)
        cid = path.claim or study_claim
        entry = registry_claim(cid) if cid else None
        # the claim's numbers are the verdict's; a study without a claim keeps its own
        p_exp = entry.expected_order if entry is not None and entry.expected_order is not None else expected_order
        p_min_given = entry.min_order if entry is not None and entry.min_order is not None else min_order
        p_min = p_min_given if p_min_given is not None else (
            p_exp - order_tolerance if p_exp is not None else math.nan)
        kind = entry.kind if entry is not None else "order"
        fit = observed_order(spacing(against, a), v, fit_range=None if kind == "floor" else fit_range,
                             order_tolerance=order_tolerance, floor_fraction=floor_fraction, min_points=min_points,
                             expected_order=p_exp, range_values=a)
        if kind == "floor":
            verdict, reason = floor_verdict(fit, p_exp, entry.floor_fraction)
        elif kind == "diagnostic":
            verdict, reason = DIAGNOSTIC, f"order {fit.order:.3g}: shown, not judged (a regression study)"
        else:
            verdict, reason = fit_verdict(fit, p_exp, p_min_given, order_tolerance,
                                          max_distance=entry.max_distance if entry is not None else None)
        used = fit.values[fit.used]
        rows.append({
            "path": path.name,
            "path_definition": path.describe(),
            "metric": metric,
            "order": fit.order,
            "constant": fit.constant,
            "n_used": int(fit.used.sum()),
            "used": tuple(_plain(used)),
            "span": float(used.max() / used.min()) if used.size and np.all(used > 0) else math.nan,
            "local_orders": tuple(round(float(p), 6) for p in fit.local_orders),
            "saturated": bool(fit.saturated.any()),
            "floor": fit.floor,
            "floor_onset": _plain(fit.values[fit.floor_index]) if fit.floor_index is not None else math.nan,
            "detected": fit.detected,
            **dict(zip(("order_floor_model", "constant_floor_model", "floor_model"),
                       fit_power_law_with_floor(fit.x, fit.error))),
            "expected_order": math.nan if p_exp is None else float(p_exp),
            "min_order": p_min,
            "source": entry.source if entry is not None else expected_order_source,
            "claim": cid or "",
            "claim_kind": kind,
            "verdict": verdict,
            "reason": reason,
            "notes": "; ".join(fit.notes),
        })
    return pd.DataFrame(rows)


def _plain(values):
    """Numbers as ints where they are integral (resolutions), else floats."""
    if np.ndim(values) == 0:
        v = float(values)
        return int(v) if v.is_integer() else v
    return [_plain(v) for v in values]


def convergence_settings(combined: xr.Dataset) -> dict:
    """The study's ``[convergence]`` table (empty when it has none)."""
    return json.loads(combined.attrs.get("convergence") or "{}")


def fit_options(settings: dict) -> dict:
    """The ``convergence_table`` keywords of a study's ``[convergence]`` table (its claim on
    its own metric): the asymptotic range (else ``fit_range``), tolerances, expected and
    minimum order. The one place that reads them, for ``sphverify convergence``, the verdicts
    and the report."""
    s = settings
    return dict(fit_range=s.get("asymptotic_range") or s.get("fit_range"),
                order_tolerance=s.get("order_tolerance", DEFAULT_ORDER_TOLERANCE),
                floor_fraction=s.get("floor_fraction", DEFAULT_FLOOR_FRACTION),
                expected_order=s.get("expected_order"), min_order=s.get("min_order"),
                expected_order_source=s.get("expected_order_source", ""), study_claim=s.get("claim"))


def convergence_from_study(combined: xr.Dataset) -> pd.DataFrame | None:
    """``convergence_table`` with the settings of the study's ``[convergence]`` table."""
    s = convergence_settings(combined)
    if not s:
        return None
    return convergence_with_spread(combined, s["metric"], against=s.get("against", "resolution"), **fit_options(s))


# --------------------------------------------------------------------------------------------
# Sensitivity: a study's perturbation axis (a 1 % change of dt, lattice seeds)


def perturbation_axis(combined: xr.Dataset) -> str | None:
    """The study's perturbation axis (``[perturbation]``), or None."""
    p = json.loads(combined.attrs.get("perturbation") or "{}")
    return p.get("axis") if p.get("axis") in combined.dims else None


def perturbation_member(combined: xr.Dataset, value) -> xr.Dataset:
    """The runs of one value of the perturbation axis, as a study without that axis."""
    axis = perturbation_axis(combined)
    member = combined.sel({axis: value})
    member = member.drop_vars(axis) if axis in member.coords else member
    member.attrs = dict(combined.attrs)
    member.attrs["axes"] = json.dumps([a for a in study_axes(combined) if a != axis])
    member.attrs.pop("perturbation", None)
    return member


def nominal_member(combined: xr.Dataset) -> xr.Dataset:
    """``combined`` itself, or its unperturbed member when it has a perturbation axis."""
    if perturbation_axis(combined) is None:
        return combined
    return perturbation_member(combined, json.loads(combined.attrs["perturbation"])["nominal"])


def convergence_with_spread(combined: xr.Dataset, metric: str, against: str = "resolution", **options) -> pd.DataFrame:
    """``convergence_table`` of the unperturbed runs, with the sensitivity of each row over the
    perturbation axis, when the study has one: the table is made for every member, and the
    row gets ``order_spread`` (max - min of the members' orders), ``order_members``,
    ``verdict_members`` and ``error_finest_spread`` (spread of the metric at the finest point
    used). The spread rule: a PASS or FAIL that another member does not share is INCONCLUSIVE
    (the verdict is decided by the perturbation, e.g. a 1 % change of the step, not by the
    scheme). Without a perturbation axis: ``convergence_table`` unchanged."""
    axis = perturbation_axis(combined)
    if axis is None:
        return convergence_table(combined, metric, against=against, **options)
    p = json.loads(combined.attrs["perturbation"])
    paths = options.pop("paths", None) or study_paths(combined, against)
    members_data = {v: perturbation_member(combined, v) for v in p["values"]}
    tables = {v: convergence_table(m, metric, against=against, paths=paths, **options)
              for v, m in members_data.items()}
    table = tables[p["nominal"]].copy()
    spreads, members, verdicts, finest = [], [], [], []
    for i, row in table.iterrows():
        rows = {v: t.iloc[i] for v, t in tables.items()}
        orders = [float(r["order"]) for r in rows.values()]
        members.append(tuple(round(o, 6) for o in orders))
        spreads.append(float(np.max(orders) - np.min(orders)) if np.all(np.isfinite(orders)) else math.nan)
        verdicts.append(tuple(str(r["verdict"]) for r in rows.values()))
        at = max(row["used"]) if row["used"] else None  # the finest resolution of the fit
        vals = []
        for m in members_data.values():
            a, e = path_points(m, metric, against, paths[i])
            hit = np.isclose(a, at) if at is not None else np.zeros(a.shape, bool)
            vals.append(float(e[hit][0]) if hit.any() else math.nan)
        finest.append(float(np.max(vals) - np.min(vals)) if np.all(np.isfinite(vals)) else math.nan)
        decided = set(verdicts[-1]) - {INCONCLUSIVE}
        if row["verdict"] in (PASS, FAIL) and set(verdicts[-1]) != {row["verdict"]}:
            flips = ", ".join(f"{verdict} at {axis} = {v}" for v, verdict in zip(p["values"], verdicts[-1]))
            table.at[i, "reason"] = (f"{row['verdict']} unperturbed, but {flips}: the perturbation decides it "
                                     f"(order spread {spreads[-1]:.3g}); was: {row['reason']}")
            table.at[i, "verdict"] = INCONCLUSIVE
        elif row["verdict"] in (PASS, FAIL):  # the spread beside the verdict wherever the reason is shown
            members_text = " / ".join(f"{o:.3g}" for o in members[-1])
            table.at[i, "reason"] = (f"{row['reason']}; order {members_text} at {axis} = "
                                     f"{' / '.join(str(v) for v in p['values'])} (spread {spreads[-1]:.3g}): "
                                     f"{row['verdict']} at every one")
        elif row["verdict"] == INCONCLUSIVE and len(decided) > 1:
            table.at[i, "reason"] = f"{row['reason']}; the members disagree ({', '.join(verdicts[-1])})"
    table["perturbation_axis"] = axis
    table["order_spread"] = spreads
    table["order_members"] = members
    table["verdict_members"] = verdicts
    table["error_finest_spread"] = finest
    return table


def metric_kind(combined: xr.Dataset, metric: str) -> str:
    """"error" (exact 0), "ratio" (exact 1) or "quantity" (exact unknown), as the case declares;
    a metric the case does not declare is a quantity."""
    kinds = json.loads(combined.attrs.get("metric_kinds") or "{}")
    name = metric[len("final_"):] if metric.startswith("final_") else metric
    return kinds.get(name, kinds.get(metric, "quantity"))


# --------------------------------------------------------------------------------------------
# Richardson extrapolation


def richardson(values, spacings, safety_factor=GCI_SAFETY_FACTOR, max_iterations=100) -> pd.Series:
    """Observed order, extrapolated value and GCI of three solutions at three spacings (any
    order; module docstring). Returns order, extrapolated, error_estimate (|f1 - extrapolated|,
    f1 the finest), gci_fine, ratio_R, r21, r32, convergence."""
    f = np.asarray(values, float)
    h = np.asarray(spacings, float)
    if f.shape != (3,) or h.shape != (3,):
        raise ValueError("richardson: needs exactly three values and three spacings")
    idx = np.argsort(h)
    (f1, f2, f3), (h1, h2, h3) = f[idx], h[idx]
    if not (h1 < h2 < h3):
        raise ValueError("richardson: spacings must be distinct")
    r21, r32 = h2 / h1, h3 / h2
    e21, e32 = f2 - f1, f3 - f2
    out = {"order": math.nan, "extrapolated": math.nan, "error_estimate": math.nan, "gci_fine": math.nan,
           "ratio_R": math.nan, "r21": r21, "r32": r32, "convergence": "undefined", "fine": f1}
    if e21 == 0 or e32 == 0:
        out["convergence"] = "exact" if e21 == 0 and e32 == 0 else "undefined"
        return pd.Series(out)
    ratio = e21 / e32
    out["ratio_R"] = ratio
    out["convergence"] = ("monotone" if 0 < ratio < 1 else "oscillatory" if -1 < ratio < 0 else "divergent")
    s = math.copysign(1.0, e32 / e21)
    p, q = 0.0, 0.0
    for _ in range(max_iterations):
        p_new = abs(math.log(abs(e32 / e21)) + q) / math.log(r21)
        arg = (r21**p_new - s) / (r32**p_new - s)
        q = math.log(arg) if arg > 0 else math.nan
        if not math.isfinite(q) or abs(p_new - p) < 1e-14 * max(1.0, p_new):
            p = p_new
            break
        p = p_new
    out["order"] = p
    if out["convergence"] == "monotone":
        rp = r21**p
        extrapolated = (rp * f1 - f2) / (rp - 1.0)
        out["extrapolated"] = extrapolated
        out["error_estimate"] = abs(f1 - extrapolated)
        out["gci_fine"] = safety_factor * abs(e21 / f1) / (rp - 1.0) if f1 != 0 else math.nan
    return pd.Series(out)


def richardson_applicability(combined: xr.Dataset, metric: str) -> str | None:
    """None when Richardson extrapolation is meaningful for ``metric``, else why not: it
    estimates an unknown exact value, so not for an error (exact 0) or a ratio (exact 1)."""
    kind = metric_kind(combined, metric)
    if kind == "error":
        return f"not applied: {metric} is an error whose exact value (0) is known"
    if kind == "ratio":
        return f"not applied: {metric} is a ratio whose exact value (1) is known"
    return None


def richardson_table(combined: xr.Dataset, metric: str, against: str = "resolution") -> pd.DataFrame:
    """Richardson estimate per path from its three finest ok runs, only where it is
    meaningful (``richardson_applicability``) and the three points converge monotonically;
    other rows give the reason in ``convergence`` and NaN estimates."""
    rows = []
    why_not = richardson_applicability(combined, metric)
    for path in study_paths(combined, against):
        a, v = path_points(combined, metric, against, path)
        ok = np.isfinite(v)
        a, v = a[ok], v[ok]
        base = {"path": path.name, "metric": metric}
        if why_not:
            rows.append({**base, "used": tuple(_plain(np.sort(a))), "convergence": why_not})
            continue
        if a.size < 3:
            rows.append({**base, "used": tuple(_plain(a)), "convergence": "too few runs"})
            continue
        finest = np.argsort(spacing(against, a))[:3]
        est = richardson(v[finest], spacing(against, a[finest])).to_dict()
        if est["convergence"] != "monotone":
            for k in ("order", "extrapolated", "error_estimate", "gci_fine"):
                est[k] = math.nan
            est["convergence"] = f"not applied: {est['convergence']} (needs three monotone points)"
        rows.append({**base, "used": tuple(_plain(np.sort(a[finest]))), **est})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------
# Work-precision


def pareto_mask(cost, error) -> np.ndarray:
    """True for the non-dominated points (lower cost and lower error are better): the one
    Pareto front of the toolkit (``sphverify.frontier.pareto_front``; non-finite points are
    never on it)."""
    return pareto_front(cost, error)


def work_precision(combined: xr.Dataset, metric: str, cost: str = "run_time_s") -> pd.DataFrame:
    """Every ok run: its axes values, ``error`` (the metric), ``cost`` and ``pareto``, sorted by
    cost."""
    axes = study_axes(combined)
    err = metric_values(combined, metric).rename("error")
    cst = metric_values(combined, cost).rename("cost")
    frame = xr.merge([err, cst]).to_dataframe().reset_index()[axes + ["error", "cost"]]
    frame = frame[np.isfinite(frame["error"]) & np.isfinite(frame["cost"])].copy()
    frame["pareto"] = pareto_mask(frame["cost"], frame["error"])
    frame.attrs.update(metric=metric, cost_variable=cost)
    return frame.sort_values(["cost", "error"]).reset_index(drop=True)


def cheapest_for_target(table: pd.DataFrame, target_error: float) -> pd.Series | None:
    """The least expensive run of a ``work_precision`` table with error <= ``target_error``
    (None when no run reaches it). It is on the Pareto front by construction."""
    reached = table[table["error"] <= target_error]
    if reached.empty:
        return None
    return reached.sort_values(["cost", "error"]).iloc[0]


# --------------------------------------------------------------------------------------------
# Command line: print the analyses of a combined dataset

CLI_NAME = "convergence"


ORDER_COLUMNS = ("path", "claim", "order", "n_used", "used", "span", "local_orders", "floor", "expected_order",
                 "min_order", "verdict", "reason")
ORDER_LEGEND = """\
Columns: claim = its entry in sphverify.claims (statement, source, tolerance: docs/claims.md);
order = least-squares slope of log error against log spacing (1/resolution) over `used`;
span = finest/coarsest resolution used; local_orders = slopes of consecutive points, coarse to
fine; floor = median error of the saturated tail (NaN: none); min_order = the order a PASS needs
(expected - tolerance unless the claim or the study sets it). Verdicts: PASS / FAIL, or
INCONCLUSIVE with fewer than 3 points, a span under 2x, an error that does not fall, or no
expected order; a floor claim (fixed h/dx) passes when the line stops converging."""


def format_order_table(table: pd.DataFrame) -> str:
    """The per-path fits with verdicts as text."""
    cols = [c for c in ORDER_COLUMNS if c in table.columns]
    if "order_spread" in table.columns:  # a perturbation axis: the sensitivity beside the order
        cols.insert(cols.index("order") + 1, "order_spread")
    return table[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}")


def check_cli_ranges(fit_range, target) -> None:
    """``--fit-range LO HI``: finite, positive, LO < HI; ``--target``: finite and positive."""
    import math

    if fit_range is not None:
        lo, hi = fit_range
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi <= 0:
            raise ConfigError(f"--fit-range: {lo:g} {hi:g} must be two finite positive values")
        if not lo < hi:
            raise ConfigError(f"--fit-range: LO {lo:g} must be below HI {hi:g}")
    if target is not None and not (math.isfinite(target) and target > 0):
        raise ConfigError(f"--target: {target:g} must be a finite error > 0")


def cli_main(argv: list[str]) -> int:
    """``sphverify convergence COMBINED.nc [--metric M] [--against resolution] [--target E]``:
    the observed order and verdict of each refinement path, Richardson estimates where they
    are meaningful, and the work-precision table."""
    import argparse
    from pathlib import Path

    from sphverify.integrity import read_combined

    p = argparse.ArgumentParser(prog="sphverify convergence", description=cli_main.__doc__, allow_abbrev=False)
    p.add_argument("path", help="a study's combined.nc or its output folder")
    p.add_argument("--metric", default=None, help="default: the study's [convergence] metric")
    p.add_argument("--against", default=None, help="swept axis to fit against (default: the study's, else resolution)")
    p.add_argument("--fit-range", nargs=2, type=float, default=None, metavar=("LO", "HI"),
                   help="fit only the points with LO <= against <= HI (default: the study's asymptotic_range, "
                        "else detected)")
    p.add_argument("--target", type=float, default=None, help="target error for the cheapest run")
    args = p.parse_args(argv)
    check_cli_ranges(args.fit_range, args.target)
    path = Path(args.path)
    if not path.exists():
        raise ConfigError(f"path: {str(path)!r} does not exist")
    if path.is_dir() and not (path / "combined.nc").is_file():
        raise ConfigError(f"path: {str(path)!r} holds no combined.nc (run `sphverify sweep` on the study first)")
    combined = read_combined(path / "combined.nc" if path.is_dir() else path)
    settings = convergence_settings(combined)
    metric = args.metric or settings.get("metric")
    if not metric:
        raise ConfigError("--metric: required (the study has no [convergence] table)")
    against = args.against or settings.get("against", "resolution")
    fit_range = args.fit_range or settings.get("asymptotic_range") or settings.get("fit_range")
    same_metric = metric == settings.get("metric")
    # the study's own claim on its metric: the same call as the verdict table (sphverify.verdicts)
    options = fit_options(settings) if same_metric else {}
    options["fit_range"] = fit_range
    table = convergence_with_spread(combined, metric, against, **options)
    source = settings.get("expected_order_source") if same_metric else None
    print(f"Observed order of {metric} per refinement path"
          + (f" (expected {settings['expected_order']:g}: {source})" if same_metric and settings.get("expected_order")
             else ""))
    print(format_order_table(table))
    print(ORDER_LEGEND)
    print()
    print(f"Richardson extrapolation of {metric}")
    why_not = richardson_applicability(combined, metric)
    if why_not:
        print(f"  {why_not}")
    else:
        print(richardson_table(combined, metric, against).to_string(index=False))
    print()
    wp = work_precision(combined, metric)
    print(f"Work-precision: {metric} against run_time_s (seconds of the time loop; wall-clock, load-dependent)")
    print(wp.to_string(index=False))
    if args.target is not None:
        best = cheapest_for_target(wp, args.target)
        print(f"\ncheapest run with {metric} <= {args.target:g}: "
              + ("none" if best is None else ", ".join(f"{k}={best[k]}" for k in wp.columns)))
    return 0
