"""Figures of a study: convergence along its refinement paths, energy budget, case time
series, work-precision and particle snapshots."""
from __future__ import annotations

import json
import math
from pathlib import Path
import numpy as np
import xarray as xr
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .common import COLORS, MAX_SNAPSHOT_RUNS, PAGE, _json, _plain, _positive, axis_label, fmt, metric_label, new_figure, point_label
from .data import RunInfo, StudyData, fit_settings


def _case_units(study) -> dict:
    """The units the study's case declares (``Case.units``); {} when the case cannot be loaded."""
    case = study.case_object
    return dict(case.units) if case is not None else {}


def _time_label(study):
    unit = _case_units(study).get("time")
    return f"time t ({unit})" if unit else "time t"


def slope_triangle(ax, x, y, order, color="#444444"):
    """A slope triangle of ``order`` below the data (log-log axes), labelled."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 1:
        return None
    x, y = x[ok], y[ok]
    lo, hi = x.min(), x.max()
    span = hi / lo if hi > lo else 2.0
    x0 = lo * span**0.1
    x1 = x0 * min(2.0, max(span**0.4, 1.25))
    y1 = y.min() * 0.8  # the triangle's top just below the lowest point
    y0 = y1 / (x1 / x0) ** order
    ax.plot([x0, x1, x1, x0], [y0, y0, y1, y0], color=color, lw=1.0)
    # keep the triangle and its labels inside the axes (not on the x-axis label)
    bottom, top = ax.get_ylim()
    ax.set_ylim(min(bottom, y0 * 0.6), top)
    ax.text(x1 * 1.04, math.sqrt(y0 * y1), f"{order:g}", color=color, fontsize=8, va="center", ha="left")
    ax.text(math.sqrt(x0 * x1), y0 * 0.88, "1", color=color, fontsize=8, va="top", ha="center")
    return Line2D([], [], color=color, lw=1.0, label=f"expected order {order:g}")


def convergence_figure(study: StudyData, c: xr.Dataset, metrics: list, against: str):
    """One log-log panel per metric: error against spacing, one line per other-axes value."""
    from sphverify.convergence import convergence_table, path_points, spacing, study_paths

    n = len(metrics)
    paths = study_paths(c, against)
    fig = new_figure(f"{study.name}: convergence",
                     f"case {study.case}; one line per refinement path ({len(paths)}); observed order p and "
                     "verdict of the fit against " + (f"dx = 1/{against}" if against == "resolution" else against))
    rows, cols = (1, 1) if n == 1 else (1, 2) if n == 2 else (2, 2)
    tables = []
    for k, metric in enumerate(metrics):
        ax = fig.add_subplot(rows, cols, k + 1)
        settings = fit_settings(study, metric)
        table = convergence_table(c, metric, against, **settings)
        tables.append((metric, table))
        expected = settings.get("expected_order")
        all_x, all_y = [], []
        handles = []
        for i, path in enumerate(paths):
            a, v = path_points(c, metric, against, path)
            color = COLORS[i % len(COLORS)]
            x = spacing(against, a)
            ok = np.isfinite(v) & (v > 0)
            if not ok.any():
                continue
            order_idx = np.argsort(x)
            match = table[table["path"] == path.name]
            row = match.iloc[0] if len(match) else None
            used_values = set(row["used"]) if row is not None else set()
            used = np.array([_plain(val) in used_values or float(val) in used_values for val in a])
            ax.plot(x[order_idx][ok[order_idx]], v[order_idx][ok[order_idx]], "-", color=color, lw=0.8, alpha=0.6)
            ax.plot(x[ok & used], v[ok & used], "o", color=color)
            ax.plot(x[ok & ~used], v[ok & ~used], "o", mfc="white", color=color)
            text = path.name
            if row is not None and math.isfinite(row["order"]):
                text += f": p = {row['order']:.2f}"
                if row.get("claim"):  # a verdict only where the fit is a claim (page 1's row)
                    text += f" ({row['verdict']})"
                xs = np.sort(x[ok & used])
                if xs.size >= 2:
                    ax.plot(xs, row["constant"] * xs ** row["order"], "--", color=color, lw=1.0)
                if row["saturated"] and math.isfinite(row["floor"]):
                    text += f", floor {row['floor']:.2g}"
            handles.append(Line2D([], [], color=color, marker="o", lw=1.0, label=text))
            all_x.extend(x[ok])
            all_y.extend(v[ok])
        if not handles:
            ax.text(0.5, 0.5, "no ok run with a positive value", transform=ax.transAxes, ha="center")
            ax.set_title(metric_label(metric))
            continue
        ax.set_xscale("log")
        ax.set_yscale("log")
        if expected is not None and expected > 0:
            tri = slope_triangle(ax, all_x, all_y, expected)
            if tri is not None:
                handles.append(tri)
        handles.append(Line2D([], [], color="gray", marker="o", mfc="white", ls="none", label="not in the fit"))
        ax.legend(handles=handles, loc="best")
        ax.set_title(metric_label(metric))
        ax.set_ylabel(metric_label(metric))
        _data_ticks(ax, all_x, against)
        tidy_log_axes(ax)
        if against == "resolution":
            ax.set_xlabel(f"particle spacing dx = 1/resolution ({_plain_unit(study)})")
        else:
            ax.set_xlabel(axis_label(against))
    return fig, tables


def _data_ticks(ax, x, against):
    """x ticks at the data's spacings (and their resolutions on a top axis): a log axis over
    less than a decade has no labelled ticks of its own."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    xs = np.unique(np.round(np.asarray(x, float), 12))
    if xs.size == 0:
        return
    ax.xaxis.set_major_locator(FixedLocator(xs))
    ax.xaxis.set_major_formatter(FuncFormatterSafe(lambda v: f"{v:.3g}"))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
    if against == "resolution":
        sec = ax.secondary_xaxis("top", functions=(_inverse, _inverse))
        sec.set_xlabel("resolution (particles per unit length)", fontsize=8)
        sec.xaxis.set_major_locator(FixedLocator(1.0 / xs))
        sec.xaxis.set_major_formatter(FuncFormatterSafe(lambda v: f"{v:.4g}"))
        sec.xaxis.set_minor_locator(NullLocator())
        sec.tick_params(labelsize=7.5)


def tidy_log_axes(ax):
    """Readable tick labels on a log axis spanning less than two decades: ticks at round
    multiples of powers of ten (1-2-5 or finer for narrower ranges, at most 7), plain numbers,
    unlabelled minor ticks.
    Wider axes keep matplotlib's decade labels; an axis with fixed (data) ticks is left alone."""
    from matplotlib.ticker import FixedLocator, NullFormatter

    for axis, get_lim in ((ax.xaxis, ax.get_xlim), (ax.yaxis, ax.get_ylim)):
        if axis.get_scale() != "log" or isinstance(axis.get_major_locator(), FixedLocator):
            continue
        lo, hi = sorted(get_lim())
        if not (lo > 0 and np.isfinite(hi)) or math.log10(hi / lo) >= 2:
            continue
        decades = math.log10(hi / lo)
        subs = ((1, 1.5, 2, 2.5, 3, 4, 5, 6, 7, 8, 9) if decades < 0.35 else (1, 2, 3, 4, 5, 6, 8) if decades < 0.7
                else (1, 2, 5) if decades < 1.3 else (1, 3))
        ticks = [m * 10.0**k for k in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
                 for m in subs]
        ticks = [t for t in ticks if lo <= t <= hi]
        if len(ticks) < 2:
            continue
        step = math.ceil(len(ticks) / 7)
        axis.set_major_locator(FixedLocator(ticks[::step]))
        axis.set_major_formatter(FuncFormatterSafe(lambda v: f"{v:.3g}"))
        axis.set_minor_formatter(NullFormatter())


def FuncFormatterSafe(fn):
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda v, pos=None: fn(v) if np.isfinite(v) else "")


def _inverse(x):
    with np.errstate(divide="ignore"):
        return 1.0 / np.asarray(x, float)


def _plain_unit(study):
    return _case_units(study).get("length", "case length")


def _same(a, b):
    try:
        return math.isclose(float(a), float(b), rel_tol=1e-9)
    except (TypeError, ValueError):
        return str(a) == str(b)


def energy_figure(study: StudyData, run: RunInfo, ds: xr.Dataset):
    """Energy budget of one run: each term's change and the balance residual against time."""
    fig = new_figure(f"{study.name}: energy budget", f"representative run: {point_label(run.point)} (status {run.status})")
    ax1 = fig.add_subplot(1, 2, 1)
    ax2 = fig.add_subplot(1, 2, 2)
    t = ds["time"].values
    terms = (("kinetic_energy", r"$E_k - E_k(0)$"), ("potential_energy", r"$E_p - E_p(0)$"),
             ("internal_energy", r"$E_c - E_c(0)$"), ("viscous_dissipated_energy", r"$E_v$ (viscous, dissipated)"),
             ("diffusion_dissipated_energy", r"$E_d$ (density diffusion, dissipated)"))
    for i, (name, label) in enumerate(terms):
        if name in ds:
            v = ds[name].values
            ax1.plot(t, v - v[0], label=label, color=COLORS[i], marker="." if t.size < 30 else None)
    ax1.axhline(0, color="k", lw=0.6)
    ax1.set_xlabel(_time_label(study))
    unit = _case_units(study).get("energy")
    ax1.set_ylabel("energy change since t = 0" + (f" ({unit} per unit depth)" if unit else ""))
    ax1.set_title("energy terms")
    ax1.legend(loc="best")
    if "energy_balance_residual" in ds:
        r = ds["energy_balance_residual"].values
        ax2.plot(t, r, color="k", marker="." if t.size < 30 else None, label="residual")
        scale = float(ds["kinetic_energy"].values[0]) if "kinetic_energy" in ds else 0.0
        title = "energy balance residual"
        if scale > 0 and np.isfinite(r).any():
            title += f"\nmax |residual| / E_k(0) = {np.nanmax(np.abs(r)) / scale:.3g}"
        ax2.set_title(title)
        ax2.set_ylabel(r"$E_k + E_p + E_c + E_v + E_d$ minus its initial value")
        ax2.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    else:
        ax2.text(0.5, 0.5, "no energy_balance_residual", transform=ax2.transAxes, ha="center")
    ax2.set_xlabel(_time_label(study))
    return fig


def _runs_with_series(study: StudyData):
    out = []
    for r in study.runs:
        if r.status in ("ok", "unstable"):
            ds = study.series(r)
            if ds is not None:
                out.append((r, ds))
    return out


def _run_styles(study, runs):
    """A colour per run: one hue per value of the axes other than resolution, lighter for the
    coarser resolutions of that group (the finest in full colour)."""
    from matplotlib.colors import to_rgb

    groups = {}
    for run, _ in runs:
        key = json.dumps({k: v for k, v in run.point.items() if k != "resolution"}, sort_keys=True, default=str)
        groups.setdefault(key, []).append(run.point.get("resolution", 0))
    hues = {key: COLORS[i % len(COLORS)] for i, key in enumerate(groups)}
    out = []
    for run, _ in runs:
        key = json.dumps({k: v for k, v in run.point.items() if k != "resolution"}, sort_keys=True, default=str)
        res = sorted(groups[key])
        rank = res.index(run.point.get("resolution", 0))
        light = 0.6 * (len(res) - 1 - rank) / max(len(res) - 1, 1)  # 0 for the finest
        rgb = np.array(to_rgb(hues[key]))
        out.append(tuple(rgb + (1.0 - rgb) * light))
    return out


def _legend_label(study, run):
    varying = {k: v for k, v in run.point.items() if k in study.axes}
    return point_label(varying, short=True) + ("" if run.status == "ok" else f" ({run.status})")


def case_figures(study: StudyData) -> list[Figure]:
    """The case-specific time-series figures (every ok or unstable run of the study)."""
    runs = _runs_with_series(study)
    if not runs:
        return []
    case = study.case_object
    fig = case.report_figure(study, runs) if case is not None else None
    return [fig if fig is not None else _generic_case_figure(study, runs)]


def _legend(ax, n_lines):
    ax.legend(loc="best", fontsize=7.5 if n_lines > 6 else 8, ncol=2 if n_lines > 8 else 1)


def _generic_case_figure(study, runs):
    fig = new_figure(f"{study.name}: max speed", f"case {study.case}")
    ax = fig.add_subplot()
    for (run, ds), color in zip(runs, _run_styles(study, runs)):
        if "max_speed" in ds:
            ax.plot(ds["time"].values, ds["max_speed"].values, color=color, label=_legend_label(study, run))
    ax.set_xlabel("time t")
    ax.set_ylabel("max |u|")
    _legend(ax, len(runs))
    return fig


def work_precision_figure(study: StudyData, c: xr.Dataset, metric: str):
    """Error against cost (time-loop wall time; particle-steps) with the Pareto front."""
    from sphverify.convergence import work_precision

    costs = [(k, lab) for k, lab in (("run_time_s", "run time of the time loop (s)"),
                                     ("particle_steps", "work: particles x time steps")) if k in c]
    if not costs:
        return None, None
    fig = new_figure(f"{study.name}: work-precision", f"{metric_label(metric)}; circled: Pareto front "
                     "(no run both cheaper and more accurate)")
    tables = []
    others = [a for a in study.axes if a not in ("resolution",)]
    for k, (cost, label) in enumerate(costs):
        ax = fig.add_subplot(1, len(costs), k + 1)
        wp = work_precision(c, metric, cost=cost)
        tables.append((cost, wp))
        if wp.empty:
            ax.text(0.5, 0.5, "no ok run", transform=ax.transAxes, ha="center")
            continue
        keys = [tuple(_plain(v) for v in row) for row in wp[others].itertuples(index=False)] if others else [()] * len(wp)
        groups = list(dict.fromkeys(keys))
        for i, g in enumerate(groups):
            sel = np.array([kk == g for kk in keys])
            ax.plot(wp["cost"][sel], wp["error"][sel], "o", color=COLORS[i % len(COLORS)],
                    label=point_label(dict(zip(others, g))) if others else "runs")
        front = wp[wp["pareto"]].sort_values("cost")
        ax.plot(front["cost"], front["error"], "-", color="k", lw=1.0, drawstyle="steps-post", label="Pareto front")
        ax.plot(front["cost"], front["error"], "o", mfc="none", mec="k", ms=10, mew=1.2)
        if "resolution" in wp:
            for x, y, r in zip(wp["cost"], wp["error"], wp["resolution"]):
                ax.annotate(fmt(r), (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7, color="#444444")
        if _positive(wp["cost"]):
            ax.set_xscale("log")
        if _positive(wp["error"]):
            ax.set_yscale("log")
        tidy_log_axes(ax)
        ax.set_xlabel(label)
        ax.set_ylabel(metric_label(metric))
        ax.set_title(f"error against {label.split(' (')[0]}" + (" (labels: resolution)" if "resolution" in wp else ""))
        ax.legend(loc="best")
    return fig, tables


def snapshot_sources(study: StudyData) -> list[tuple[str, Path]]:
    """(label, file) of the runs with particle snapshots (a ``snapshot`` dimension in the run
    file): per value of the axes other than resolution the run with the most particles (the
    coarser ones look alike), at most MAX_SNAPSHOT_RUNS; else the files in ``snapshots/``."""
    def size(r):
        n = r.scalars.get("n_particles", math.nan)
        return -n if math.isfinite(n) else 0.0

    found, seen = [], set()
    for r in sorted(study.runs, key=size):
        if r.run_file is None or not r.run_file.is_file() or r.status not in ("ok", "unstable"):
            continue
        key = json.dumps({k: v for k, v in r.point.items() if k != "resolution"}, sort_keys=True, default=str)
        if key in seen:
            continue
        try:
            with xr.open_dataset(r.run_file) as ds:
                has = ds.sizes.get("snapshot", 0) > 0 and "x" in ds and "y" in ds
        except Exception:
            has = False
        if has:
            seen.add(key)
            found.append((point_label(r.point), r.run_file))
    if not found:
        folder = study.path / "snapshots"
        files = sorted(folder.rglob("*.nc")) if folder.is_dir() else []
        found = [(f.stem, f) for f in files]
    return found[:MAX_SNAPSHOT_RUNS]


def _snapshot_times(ds, picks):
    if "snapshot_time" in ds.variables:
        return [float(v) for v in ds["snapshot_time"].values[picks]]
    if "time" in ds.variables and ds["time"].dims == ("snapshot",):
        return [float(v) for v in ds["time"].values[picks]]
    return [math.nan] * len(picks)


def snapshot_figure(study: StudyData, label: str, path: Path):
    """Particles at the first, middle and last snapshot, coloured by pressure (top row) and by
    speed |u| (bottom row, when the snapshot has velocities); free-surface particles ringed."""
    with xr.open_dataset(path) as ds:
        n = ds.sizes.get("snapshot", 0)
        if n == 0 or "x" not in ds or "y" not in ds:
            return None
        picks = sorted({0, n // 2, n - 1})
        names = [v for v in ("x", "y", "pressure", "free_surface", "u", "v") if v in ds]
        sub = ds[names].isel(snapshot=picks).load()
        times = _snapshot_times(ds, picks)
        resolution = _json(ds.attrs.get("config"), {}).get("resolution") or ds.attrs.get("resolution")
    fields = []
    if "pressure" in sub:
        unit = _case_units(study).get("pressure")
        fields.append((sub["pressure"].values, "pressure p" + (f" ({unit})" if unit else ""), "viridis"))
    if "u" in sub and "v" in sub:
        unit = _case_units(study).get("speed")
        fields.append((np.hypot(sub["u"].values, sub["v"].values), "speed |u|" + (f" ({unit})" if unit else ""),
                       "magma"))
    if not fields:
        fields.append((None, "", None))
    has_fs = "free_surface" in sub and bool(np.any(sub["free_surface"].values))
    fig = new_figure(f"{study.name}: particles", label + ("; black rings: free-surface particles" if has_fs else ""))
    x_all, y_all = sub["x"].values, sub["y"].values
    xlo, xhi = np.nanmin(x_all), np.nanmax(x_all)
    ylo, yhi = np.nanmin(y_all), np.nanmax(y_all)
    extent = max(xhi - xlo, yhi - ylo, 1e-12)
    n_part = x_all.shape[-1]
    dx = (1.0 / float(resolution)) if resolution else extent / math.sqrt(max(n_part, 1))
    # marker area ~ the particle spacing in points for the panel's size (equal aspect)
    panel_w = (PAGE[0] - 1.8) / len(picks)
    panel_h = (PAGE[1] - 1.6) / len(fields)
    scale = min(panel_w / max(xhi - xlo, 1e-12), panel_h / max(yhi - ylo, 1e-12)) * 72
    size = float(np.clip((0.85 * dx * scale) ** 2, 0.2, 60.0))
    unit = _case_units(study).get("length", "")
    for row, (values, clabel, cmap) in enumerate(fields):
        axes = [fig.add_subplot(len(fields), len(picks), row * len(picks) + k + 1) for k in range(len(picks))]
        kw = {}
        if values is not None:
            finite = values[np.isfinite(values)]
            vmin, vmax = np.percentile(finite, [1, 99]) if finite.size else (0.0, 1.0)
            if vmin == vmax:
                vmin, vmax = vmin - 1e-12, vmax + 1e-12
            kw = dict(cmap=cmap, vmin=vmin, vmax=vmax)
        sc = None
        for k, ax in enumerate(axes):
            xs, ys = x_all[k], y_all[k]
            if values is not None:
                sc = ax.scatter(xs, ys, c=values[k], s=size, linewidths=0, **kw)
            else:
                ax.scatter(xs, ys, s=size, linewidths=0, color=COLORS[0])
            if has_fs:
                fs = sub["free_surface"].values[k].astype(bool)
                ax.scatter(xs[fs], ys[fs], s=size * 1.5, facecolors="none", edgecolors="k", linewidths=0.3)
            ax.set_aspect("equal")
            ax.set_xlim(xlo - 0.03 * extent, xhi + 0.03 * extent)
            ax.set_ylim(ylo - 0.03 * extent, yhi + 0.03 * extent)
            ax.grid(False)
            t = times[k]
            ax.set_title((f"t = {t:.3g}" if math.isfinite(t) else f"snapshot {picks[k]}")
                         + (f": {clabel.split(' (')[0]}" if clabel else ""), fontsize=9.5)
            ax.set_xlabel(f"x ({unit})" if unit else "x")
            ax.set_ylabel(f"y ({unit})" if unit else "y")
        if sc is not None:
            fig.colorbar(sc, ax=axes, shrink=0.85, label=clabel)
    return fig
