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

from .common import MAX_SNAPSHOT_RUNS, PAGE, _json, _plain, positive, axis_label, fmt, metric_label, new_figure, point_label
from .data import RunInfo, StudyData, fit_settings
from .style import (NEUTRAL, PRESSURE_CMAP, SPEED_CMAP, legend_outside, order_text, reference_slopes, series_style,
                    unit_label)
from .style import slope_triangle  # noqa: F401  (re-exported: sphverify.report.slope_triangle)


def _case_units(study) -> dict:
    """The units the study's case declares (``Case.units``); {} when the case cannot be loaded."""
    case = study.case_object
    return dict(case.units) if case is not None else {}


def time_label(study):
    return unit_label("time t", _case_units(study).get("time"))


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
        diagnostic = metric in _diagnostics(study)
        all_x, all_y = [], []
        handles = []
        for i, path in enumerate(paths):
            a, v = path_points(c, metric, against, path)
            style = series_style(path.name)
            color = style["color"]
            x = spacing(against, a)
            ok = np.isfinite(v) & (v > 0)
            if not ok.any():
                continue
            order_idx = np.argsort(x)
            match = table[table["path"] == path.name]
            row = match.iloc[0] if len(match) else None
            used_values = set(row["used"]) if row is not None else set()
            used = np.array([_plain(val) in used_values or float(val) in used_values for val in a])
            mk = style["marker"]
            ax.plot(x[order_idx][ok[order_idx]], v[order_idx][ok[order_idx]], ls=style["ls"], color=color, lw=0.8,
                    alpha=0.6)
            ax.plot(x[ok & used], v[ok & used], mk, color=color, ls="none")
            ax.plot(x[ok & ~used], v[ok & ~used], mk, mfc="white", color=color, ls="none")
            text = path.name
            if row is not None:
                n_used = int(row["n_used"])
                # a verdict only where the fit is a claim (page 1's row)
                claimed = n_used >= 3 and not diagnostic and bool(row.get("claim"))
                text += ": " + order_text(row["order"], n_used, row["verdict"] if claimed else "")
                xs = np.sort(x[ok & used])
                if n_used >= 3 and math.isfinite(row["order"]) and xs.size >= 2:
                    ax.plot(xs, row["constant"] * xs ** row["order"], "--", color=color, lw=1.0)
                if n_used >= 3 and row["saturated"] and math.isfinite(row["floor"]):
                    text += f", floor {row['floor']:.2g}"
            handles.append(Line2D([], [], color=color, marker=mk, ls=style["ls"], lw=1.0, label=text))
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
        else:  # no expected order: reference slopes to read the observed one against
            handles.extend(reference_slopes(ax, all_x, all_y, (1, 2)))
        handles.append(Line2D([], [], color="gray", marker="o", mfc="white", ls="none", label="not in the fit"))
        legend_outside(ax, handles=handles)
        ax.set_title(metric_label(metric) + ("\ndiagnostic: no verdict (see the text)" if diagnostic else ""))
        ax.set_ylabel(metric_label(metric))
        _data_ticks(ax, all_x, against)
        tidy_log_axes(ax)
        if against == "resolution":
            ax.set_xlabel(unit_label("particle spacing dx = 1/resolution", _plain_unit(study)))
        else:
            ax.set_xlabel(axis_label(against))
    return fig, tables


def _diagnostics(study) -> dict:
    """The case's measured quantities shown without a verdict, with the reason (``Case.diagnostics``)."""
    case = study.case_object
    return dict(getattr(case, "diagnostics", {}) or {}) if case is not None else {}


def diagnostic_notes(study, metrics) -> list[str]:
    """One paragraph per diagnostic metric on the study's panels: the case's explanation, and
    what this study measured of it (range over the ok runs at t_end) with the mean density
    drift of each run's last snapshot (mass is conserved: a drift of the mean density is the
    particle volumes no longer tiling the domain)."""
    out = []
    diag = _diagnostics(study)
    for metric in metrics:
        if metric not in diag:
            continue
        values = [r.scalars.get(f"final_{metric}", math.nan) for r in study.ok_runs()]
        values = [v for v in values if math.isfinite(v)]
        measured = (f" Measured here at t_end: {100 * min(values):.0f}-{100 * max(values):.0f} % over "
                    f"{len(values)} ok runs." if values else "")
        drifts = []
        for r in study.ok_runs():
            if r.run_file is None or not Path(r.run_file).is_file():
                continue
            try:
                with xr.open_dataset(r.run_file) as ds:
                    if ds.sizes.get("snapshot", 0) and "rho" in ds:
                        rho0 = float(_json(ds.attrs.get("config"), {}).get("rho0", 1.0) or 1.0)
                        first, last = float(ds["rho"].isel(snapshot=0).mean()), float(ds["rho"].isel(snapshot=-1).mean())
                        drifts.append(f"{point_label(r.point, short=True)} {100 * (last - first) / rho0:+.2f} %")
            except Exception:  # an unreadable file: no drift to show
                continue
        drift = (" Mean density drift, first to last snapshot: " + "; ".join(drifts) + ".") if drifts else ""
        out.append(f"{metric_label(metric)}: {diag[metric]}{measured}{drift}")
    return out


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
    t = ds["time"].values
    terms_present = [ds[n].values for n in ("kinetic_energy", "potential_energy", "internal_energy") if n in ds]
    aliased = _undersampled(t, terms_present)
    fig = new_figure(f"{study.name}: energy budget", f"representative run: {point_label(run.point)} (status {run.status})"
                     + (f"\n{aliased}" if aliased else ""))
    ax1 = fig.add_subplot(1, 2, 1)
    ax2 = fig.add_subplot(1, 2, 2)
    terms = (("kinetic_energy", r"$E_k - E_k(0)$"), ("potential_energy", r"$E_p - E_p(0)$"),
             ("internal_energy", r"$E_c - E_c(0)$"), ("viscous_dissipated_energy", r"$E_v$ (viscous, dissipated)"),
             ("diffusion_dissipated_energy", r"$E_d$ (density diffusion, dissipated)"))
    marker = "." if t.size <= 120 else None  # the samples visible: a coarse sampling is not hidden
    for name, label in terms:
        if name in ds:
            v = ds[name].values
            st = series_style(name, group="energy")
            ax1.plot(t, v - v[0], label=label, color=st["color"], ls=st["ls"], marker=marker, ms=3)
    ax1.axhline(0, color="k", lw=0.6)
    ax1.set_xlabel(time_label(study))
    unit = _case_units(study).get("energy")  # already "... per unit depth" in 2D
    ax1.set_ylabel(unit_label("energy change since t = 0", unit))
    ax1.set_title("energy terms")
    legend_outside(ax1)
    if "energy_balance_residual" in ds:
        r = ds["energy_balance_residual"].values
        ax2.plot(t, r, color=NEUTRAL, marker=marker, ms=3, label="residual")
        scale = float(ds["kinetic_energy"].values[0]) if "kinetic_energy" in ds else 0.0
        title = "energy balance residual"
        if scale > 0 and np.isfinite(r).any():
            title += f"\nmax |residual| / E_k(0) = {np.nanmax(np.abs(r)) / scale:.3g}"
        ax2.set_title(title)
        ax2.set_ylabel(unit_label(r"$E_k + E_p + E_c + E_v + E_d$ minus its initial value", unit))
        ax2.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    else:
        ax2.text(0.5, 0.5, "no energy_balance_residual", transform=ax2.transAxes, ha="center")
    ax2.set_xlabel(time_label(study))
    return fig


def _undersampled(t, series) -> str:
    """A note when a series oscillates faster than the outputs resolve it: more than one
    extremum per three samples (a period shorter than about six outputs draws a sawtooth)."""
    n = len(t)
    for v in series:
        v = np.asarray(v, float)
        d = np.diff(v)
        d = d[np.isfinite(d) & (d != 0)]
        if n >= 8 and d.size and np.sum(np.diff(np.sign(d)) != 0) > n / 3:
            dt = (t[-1] - t[0]) / max(n - 1, 1)
            return (f"(outputs every {dt:.3g}: an oscillation faster than ~6 outputs per period is "
                    "undersampled; raise n_outputs)")
    return ""


def _runs_with_series(study: StudyData):
    out = []
    for r in study.runs:
        if r.status in ("ok", "unstable"):
            ds = study.series(r)
            if ds is not None:
                out.append((r, ds))
    return out


def run_styles(study, runs):
    """A colour per run: one hue per value of the axes other than resolution, lighter for the
    coarser resolutions of that group (the finest in full colour)."""
    from matplotlib.colors import to_rgb

    groups = {}
    for run, _ in runs:
        key = json.dumps({k: v for k, v in run.point.items() if k != "resolution"}, sort_keys=True, default=str)
        groups.setdefault(key, []).append(run.point.get("resolution", 0))
    hues = {key: series_style(", ".join(f"{k} = {v}" for k, v in json.loads(key).items()) or "runs")["color"]
            for key in groups}
    out = []
    for run, _ in runs:
        key = json.dumps({k: v for k, v in run.point.items() if k != "resolution"}, sort_keys=True, default=str)
        res = sorted(groups[key])
        rank = res.index(run.point.get("resolution", 0))
        light = 0.6 * (len(res) - 1 - rank) / max(len(res) - 1, 1)  # 0 for the finest
        rgb = np.array(to_rgb(hues[key]))
        out.append(tuple(rgb + (1.0 - rgb) * light))
    return out


def legend_label(study, run):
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


def legend(ax, n_lines):
    legend_outside(ax, fontsize=7.5 if n_lines > 6 else 8, ncol=2 if n_lines > 16 else 1)


def _generic_case_figure(study, runs):
    fig = new_figure(f"{study.name}: max speed", f"case {study.case}")
    ax = fig.add_subplot()
    for (run, ds), color in zip(runs, run_styles(study, runs)):
        if "max_speed" in ds:
            ax.plot(ds["time"].values, ds["max_speed"].values, color=color, label=legend_label(study, run))
    ax.set_xlabel(time_label(study))
    ax.set_ylabel(unit_label("max |u|", _case_units(study).get("speed")))
    legend(ax, len(runs))
    return fig


def work_precision_figure(study: StudyData, c: xr.Dataset, metric: str):
    """Error against cost (time-loop wall time; particle-steps) with the Pareto front. A cost
    that is the same for every run (one x value) gets no panel: the subtitle says so. Each group
    keeps its colour on both panels (``series_style``)."""
    from sphverify.convergence import work_precision

    costs = [(k, lab) for k, lab in (("run_time_s", "run time of the time loop (s)"),
                                     ("particle_steps", "work: particles x time steps")) if k in c]
    if not costs:
        return None, None
    tables, panels, flat = [], [], []
    for cost, label in costs:
        wp = work_precision(c, metric, cost=cost)
        tables.append((cost, wp))
        values = np.asarray(wp["cost"], float) if not wp.empty else np.array([])
        values = values[np.isfinite(values)]
        if values.size and np.allclose(values, values[0], rtol=1e-9):
            flat.append(f"{label.split(' (')[0]} is {fmt(values[0])} for every run")
        else:
            panels.append((cost, label, wp))
    if not panels:
        return None, tables
    fig = new_figure(f"{study.name}: work-precision", f"{metric_label(metric)}; circled: Pareto front "
                     "(no run both cheaper and more accurate)" + (f"\n{'; '.join(flat)}: no panel" if flat else ""))
    others = [a for a in study.axes if a not in ("resolution",)]
    for k, (cost, label, wp) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        if wp.empty:
            ax.text(0.5, 0.5, "no ok run", transform=ax.transAxes, ha="center")
            continue
        keys = [tuple(_plain(v) for v in row) for row in wp[others].itertuples(index=False)] if others else [()] * len(wp)
        groups = sorted(dict.fromkeys(keys), key=str)  # the same order on every panel
        handles = []
        for g in groups:
            sel = np.array([kk == g for kk in keys])
            name = point_label(dict(zip(others, g))) if others else "runs"
            st = series_style(name)
            ax.plot(wp["cost"][sel], wp["error"][sel], st["marker"], color=st["color"], ls="none")
            handles.append(Line2D([], [], color=st["color"], marker=st["marker"], ls="none", label=name))
        front = wp[wp["pareto"]].sort_values("cost")
        if len(front) >= 2:
            ax.plot(front["cost"], front["error"], "-", color=NEUTRAL, lw=1.0, drawstyle="steps-post")
            handles.append(Line2D([], [], color=NEUTRAL, lw=1.0, marker="o", mfc="none", ms=9,
                                  label="Pareto front"))
        else:
            handles.append(Line2D([], [], color=NEUTRAL, ls="none", marker="o", mfc="none", ms=9,
                                  label="Pareto front: one run"))
        ax.plot(front["cost"], front["error"], "o", mfc="none", mec=NEUTRAL, ms=10, mew=1.2)
        if "resolution" in wp:
            for x, y, r in zip(wp["cost"], wp["error"], wp["resolution"]):
                ax.annotate(fmt(r), (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7, color=NEUTRAL)
        if positive(wp["cost"]):
            ax.set_xscale("log")
        if positive(wp["error"]):
            ax.set_yscale("log")
        tidy_log_axes(ax)
        ax.set_xlabel(label)
        ax.set_ylabel(metric_label(metric))
        ax.set_title(f"error against {label.split(' (')[0]}" + (" (labels: resolution)" if "resolution" in wp else ""))
        legend_outside(ax, handles=handles)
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


def snapshot_figure(study: StudyData, label: str, path: Path, alike: tuple = (), alike_diff: float = 0.0):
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
        fields.append((sub["pressure"].values, unit_label("pressure p", unit), PRESSURE_CMAP))
    if "u" in sub and "v" in sub:
        unit = _case_units(study).get("speed")
        fields.append((np.hypot(sub["u"].values, sub["v"].values), unit_label("speed |u|", unit), SPEED_CMAP))
    if not fields:
        fields.append((None, "", None))
    has_fs = "free_surface" in sub and bool(np.any(sub["free_surface"].values))
    subtitle = label + ("; black rings: free-surface particles" if has_fs else "")
    if alike:
        subtitle += (f"\nalike (last snapshot within {100 * alike_diff:.2g} % of this pressure range and particle "
                     f"positions), not drawn again: {'; '.join(alike)}")
    fig = new_figure(f"{study.name}: particles", subtitle)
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
                ax.scatter(xs, ys, s=size, linewidths=0, color=NEUTRAL)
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
            ax.set_xlabel(unit_label("x", unit))
            ax.set_ylabel(unit_label("y", unit))
        if sc is not None:
            fig.colorbar(sc, ax=axes, shrink=0.85, label=clabel)
    return fig


def snapshot_fields(path: Path):
    """(x, y, pressure) of the last snapshot of a run file (None when it has none)."""
    with xr.open_dataset(path) as ds:
        if ds.sizes.get("snapshot", 0) == 0 or "pressure" not in ds:
            return None
        last = ds.isel(snapshot=-1)
        return last["x"].values, last["y"].values, last["pressure"].values


SNAPSHOT_ALIKE = 0.02  # runs whose last pressure fields differ by < 2 % of its range share one page


def group_alike_snapshots(sources: list) -> list[tuple[str, Path, list[str], float]]:
    """``(label, file, alike labels, largest difference)`` per page: a run whose particles sit
    where the shown one's do and whose last pressure field differs from it by less than
    ``SNAPSHOT_ALIKE`` of the shown field's range (max norm) is named on that page, not drawn
    again (the pages would look the same)."""
    pages = []
    for label, path in sources:
        fields = snapshot_fields(path)
        placed = False
        for page in pages:
            ref = page[4]
            if fields is None or ref is None or fields[2].shape != ref[2].shape:
                continue
            span = float(np.nanmax(ref[2]) - np.nanmin(ref[2])) or 1.0
            extent = max(float(np.nanmax(ref[0]) - np.nanmin(ref[0])), float(np.nanmax(ref[1]) - np.nanmin(ref[1])),
                         1e-12)
            diff = max(float(np.nanmax(np.abs(fields[2] - ref[2]))) / span,
                       max(float(np.nanmax(np.abs(fields[k] - ref[k]))) for k in range(2)) / extent)
            if diff < SNAPSHOT_ALIKE:
                page[2].append(label)
                page[3] = max(page[3], diff)
                placed = True
                break
        if not placed:
            pages.append([label, path, [], 0.0, fields])
    return [(p[0], p[1], p[2], p[3]) for p in pages]
