"""Report sections: per study, CI thresholds, the verdict table, operator consistency,
stability, benchmarks and work-precision."""
from __future__ import annotations

import math
from pathlib import Path
import numpy as np
import xarray as xr

from .common import _plain, _style, axis_label, fmt, new_figure
from .layout import ReportWriter, Table
from .budget import error_budget_table
from .data import StudyData, against_axis, convergence_metrics, representative_run, with_derived
from .figures import (_data_ticks, case_figures, convergence_figure, diagnostic_notes, energy_figure,
                      group_alike_snapshots,
                      snapshot_figure, snapshot_sources, tidy_log_axes, work_precision_figure)


def setup_table(study: StudyData) -> Table:
    c = study.combined
    rows = [("study", study.name), ("case", study.case), ("description", study.description or "-")]
    if c is not None:
        for a in study.axes:
            rows.append((f"swept: {axis_label(a)}", ", ".join(fmt(_plain(v)) for v in c[a].values)))
    for k, v in sorted(study.fixed.items()):
        rows.append((f"fixed: {k}", fmt(v)))
    if study.settings:
        rows.append(("convergence", ", ".join(f"{k} = {fmt(v)}" for k, v in study.settings.items())))
    counts = {}
    for r in study.runs:
        counts[r.status] = counts.get(r.status, 0) + 1
    rows.append(("runs", ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none"))
    if c is not None:
        for key in ("git_commit", "sphverify_version", "created", "host"):
            if key in c.attrs:
                rows.append((key, str(c.attrs[key])))
    rep = representative_run(study)
    if rep is not None and rep.config:
        shown = {k: v for k, v in sorted(rep.config.items()) if k not in study.axes and k not in study.fixed}
        rows.append(("other resolved options", ", ".join(f"{k}={fmt(v)}" for k, v in shown.items())))
    return Table(["item", "value"], [list(r) for r in rows], title="Setup", max_chars_pdf=150)


def run_table(study: StudyData) -> Table:
    scalars = []
    declared = tuple(getattr(study.case_object, "report_scalars", ()) or ())
    for name in declared + ("energy_residual_max", "n_particles", "n_steps",
                                                        "run_time_s", "wall_time_s"):
        if any(name in r.scalars for r in study.runs) and name not in scalars:
            scalars.append(name)
    if not declared:  # a case that declares none: its final errors
        extra = sorted({k for r in study.runs for k in r.scalars if k.startswith("final_") and "error" in k})
        scalars = extra + scalars
    axes = study.axes or ["run"]
    rows, status = [], []
    for r in study.runs:
        rows.append([r.point.get(a, "-") for a in axes] + [r.status]
                    + [r.scalars.get(s, math.nan) for s in scalars] + [r.error or ""])
        status.append("" if r.status == "ok" else "fail")
    columns = [axis_label(a) for a in axes] + ["status"] + [s.replace("final_", "") for s in scalars] + ["error"]
    if not any(r.error for r in study.runs):
        columns, rows = columns[:-1], [row[:-1] for row in rows]
    return Table(columns, rows, title="Runs", row_status=status, max_chars_pdf=40,
                 note="Final values (last output time) of the time series and the case's scalar summaries; "
                      "run_time_s is the time loop, wall_time_s the whole run including Numba's compilation "
                      "or cache load.")


def convergence_tables(tables, against) -> Table:
    """The per-path fits of every metric, with their verdicts (sphverify.convergence)."""
    rows, status = [], []
    for metric, t in tables:
        for _, row in t.iterrows():
            # a verdict only where the fit is a claim (the same row as page 1); other fits are diagnostics
            claimed = bool(row.get("claim"))
            rows.append([metric, row["path"], row["order"], row["n_used"], row["used"], row["span"],
                         row["local_orders"], row["floor"] if row["saturated"] else "-", row["expected_order"],
                         f"{row['verdict']} ({row['claim']})" if claimed else "diagnostic",
                         row["reason"] if claimed else "no claim on this metric's order: shown, not judged"])
            status.append({"PASS": "pass", "FAIL": "fail"}.get(row["verdict"], "warn") if claimed else "")
    return Table(["metric", "path", "order", "points", f"{against} used", "span", "local orders (coarse to fine)",
                  "floor", "expected", "verdict", "reason"], rows, title="Fitted orders and verdicts",
                 row_status=status,
                 note="sphverify.convergence.convergence_table: least-squares slope of log error against log "
                      "spacing along each refinement path, over the study's asymptotic_range (else the detected "
                      "range). PASS: order >= expected - 0.2 (or the study's min_order); INCONCLUSIVE: fewer than "
                      "3 points, a span under 2x, an error that does not fall, or no expected order.")


def richardson_block(c, axes, metric, against) -> Table | None:
    from sphverify.convergence import richardson_applicability, richardson_table

    if c.sizes.get(against, 0) < 3:
        return None
    why_not = richardson_applicability(c, metric)
    if why_not:
        return Table(["metric", "Richardson extrapolation"], [[metric, why_not]],
                     title=f"Richardson extrapolation of {metric}")
    t = richardson_table(c, metric, against)
    if t.empty:
        return None
    rows = [[row.get("path"), row.get("used"), row.get("order", math.nan), row.get("extrapolated", math.nan),
             row.get("gci_fine", math.nan), row.get("convergence")] for _, row in t.iterrows()]
    return Table(["path", f"{against} used", "order", "extrapolated", "GCI (fine)", "convergence"], rows,
                 title=f"Richardson extrapolation of {metric} (three finest runs per path)",
                 note="Celik et al. (2008); only for a quantity with an unknown exact value and three "
                      "monotonically converging points.")


def study_section(w: ReportWriter, study: StudyData):
    w.heading(f"Study {study.name} ({study.case or 'unknown case'})", 1)
    if study.description:
        w.paragraph(study.description)
    w.table(setup_table(study))
    c = study.combined
    if c is None:
        w.note(f"{study.path / 'combined.nc'} does not exist (sweep interrupted or still running): "
               "only the run files are listed.")
        w.table(run_table(study))
        return
    cx = with_derived(c)
    against = against_axis(study)
    metrics = convergence_metrics(study, cx)
    tables = []
    if against is None:
        w.note("No swept resolution axis with at least two values: no convergence plot.")
    elif not study.ok_runs():
        w.note("No ok run: no convergence plot.")
    elif not metrics:
        w.note("No error metric with a positive value on an ok run: no convergence plot.")
    else:
        with _style():
            fig, tables = convergence_figure(study, cx, metrics, against)
        w.figure(fig, "Error against particle spacing, log-log; filled points are in the fit, dashed the "
                      "fitted power law, the triangle the expected order.")
        w.table(convergence_tables(tables, against))
        for text in diagnostic_notes(study, metrics):
            w.paragraph(text)
        rt = richardson_block(cx, study.axes, metrics[0], against)
        if rt is not None:
            w.table(rt)
    budget = error_budget_table(study)
    if budget is not None:
        w.table(budget)
    rep = representative_run(study)
    ds = study.series(rep) if rep is not None else None
    if ds is not None:
        with _style():
            w.figure(energy_figure(study, rep, ds), "Energy budget of the representative run (most particles).")
    else:
        w.note("No run with time series: no energy budget.")
    with _style():
        for fig in case_figures(study):
            w.figure(fig, "Case-specific time series of every ok (or unstable, up to its failure) run.")
    wp_metric = metrics[0] if metrics else None
    if wp_metric is not None and study.ok_runs():
        with _style():
            fig, _ = work_precision_figure(study, cx, wp_metric)
        if fig is not None:
            w.figure(fig, "Work-precision: error against cost of every ok run; the step line is the Pareto front.")
    w.table(run_table(study))
    sources = snapshot_sources(study)
    if sources:
        for label, path, alike, diff in group_alike_snapshots(sources):
            with _style():
                fig = snapshot_figure(study, label, path, tuple(alike), diff)
            if fig is not None:
                w.figure(fig, f"Particles of {label} ({path.name})" + (f"; alike: {'; '.join(alike)}" if alike else "")
                         + ".")
    else:
        w.note("No particle snapshots recorded (run with --snapshots N to add particle plots).")


def threshold_rows(thresholds, study_dirs):
    """Rows (dicts) of every threshold on every study folder; one NO MATCH row for a threshold
    that no run of any study matches."""
    from sphverify.check import evaluate, load_runs

    rows = []
    matched = set()
    for d in study_dirs:
        try:
            runs = load_runs(d)
        except (ValueError, FileNotFoundError):
            continue
        table = evaluate(thresholds, runs, allow_unmatched=True)
        for r in table.to_dict("records"):
            if r["result"] == "SKIP":
                continue
            matched.add(r["threshold"])
            rows.append({**r, "study": d.name})
    by_index = {t.index: t for t in thresholds}
    for t in thresholds:
        if t.index not in matched:
            bound = " ".join(f"{k} {v:.4g}" for k, v in (("min", t.min), ("max", t.max)) if v is not None)
            metric = t.metric if t.statistic == "final" else f"order({t.metric} vs {t.against})"
            rows.append({"threshold": t.index, "origin": t.origin, "claim": t.claim, "metric": metric,
                         "where": ", ".join(f"{k}={v}" for k, v in t.where.items()) or "*", "run": "-",
                         "value": math.nan, "bound": bound, "margin": math.nan, "result": "NO MATCH",
                         "detail": "not run here: no run of any study under reports/studies matches",
                         "study": "-"})
    rows.sort(key=lambda r: (r["threshold"], r["study"], r["run"]))
    for r in rows:
        t = by_index[r["threshold"]]
        r["case"], r["note"] = t.case, t.note
    return rows


def threshold_table(rows) -> Table:
    status = {"PASS": "pass", "FAIL": "fail", "NO MATCH": "warn", "INCONCLUSIVE": "warn"}
    return Table(["#", "origin", "case", "metric", "where", "study", "run / line", "value", "bound", "margin",
                  "result", "detail", "note"],
                 [[r["threshold"], r.get("origin", ""), r["case"], r["metric"], r["where"], r["study"], r["run"],
                   r["value"], r["bound"], "-" if not math.isfinite(r["margin"]) else f"{100 * r['margin']:+.1f}%",
                   r["result"], r["detail"], r["note"]] for r in rows],
                 title="Every CI threshold on every study", row_status=[status.get(r["result"], "") for r in rows],
                 max_chars_pdf=60,
                 note="sphverify.check.evaluate on each study folder. Margin (max - value)/|max| or "
                      "(value - min)/|min| (the smaller with both), negative = failed. NO MATCH: no run "
                      "in these reports matches the threshold's case and where (CI runs the study itself).")


def threshold_summary(rows) -> str:
    if rows is None:
        return "no thresholds file"
    counts = {}
    for r in rows:
        counts[r["result"]] = counts.get(r["result"], 0) + 1
    n = len({r["threshold"] for r in rows})
    return f"{n} thresholds, {len(rows)} checks: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))


def thresholds_section(w: ReportWriter, by_file: dict, errors: dict):
    w.heading("CI thresholds", 1)
    w.paragraph("Origins: theory (exact value and a discretisation bound), order (observed order at least "
                "p_min along a path), regression (a measured value times a factor: it guards against change "
                "and certifies nothing). Only PASS counts as passed.")
    for path, error in errors.items():
        w.note(f"thresholds file {path} not evaluated: {error}")
    for path, rows in by_file.items():
        w.heading(f"Thresholds file {Path(str(path)).name}", 2)
        w.paragraph(f"{path}: {threshold_summary(rows)}.")
        w.table(threshold_table(rows))


def verdict_section(w: ReportWriter, rows):
    """The verdict table (sphverify.verdicts): the report's first page, grouped by claim (lecture
    claims, toolkit expectations, regression guards) with counts per group, each row's source,
    the regression guards of a claim listed under it, and one line per FAIL of what the source
    says beside what was measured."""
    from sphverify.claims import GROUP_TITLES, GROUPS
    from sphverify.verdicts import NOT_RUN, fail_line, group_counts

    w.heading("Verdicts", 1)
    counts = group_counts(rows)

    def count_text(c):
        text = f"{c['PASS']} PASS, {c['FAIL']} FAIL, {c['INCONCLUSIVE']} INCONCLUSIVE"
        return text + (f" ({c[NOT_RUN]} not run here, not counted)" if c[NOT_RUN] else "")

    w.paragraph("; ".join(f"{GROUP_TITLES[g]}: {count_text(counts[g])}" for g in GROUPS) + ".")
    w.paragraph("Every row is computed from the datasets of this reports folder and names its claim in the "
                "registry (sphverify.claims; derivations in docs/claims.md): statement, source, tolerance and its "
                "origin. Lecture claims quote a slide (or the paper a slide cites); toolkit expectations come "
                "from other literature, exact solutions or this toolkit's own derivations; regression guards "
                "(a band at one resolution, CI thresholds) guard against change and verify nothing. FAIL and "
                "INCONCLUSIVE are honest outcomes, not errors.")
    if not rows:
        w.note("no study, thresholds or consistency dataset found: nothing to judge.")
        return
    status = {"PASS": "pass", "FAIL": "fail"}
    for g in GROUPS:
        group_rows = [r for r in rows if r.group == g]
        if not group_rows:
            continue
        w.heading(f"{GROUP_TITLES[g]}: {count_text(counts[g])}", 2)
        table_rows, row_status = [], []
        for r in group_rows:
            table_rows.append([r.claim_id, r.claim, r.expected, r.observed, r.verdict, r.source])
            # not run here / diagnostic: listed without a status (they are not verdicts)
            row_status.append(status.get(r.verdict, "warn") if r.verdict in ("PASS", "FAIL", "INCONCLUSIVE") else "")
            for guard in r.guard_rows:  # listed under the claim, counted in the regression group
                table_rows.append(["  guard", guard.claim, guard.expected, guard.observed, guard.verdict,
                                   "regression guard (counted under Regression guards)"])
                row_status.append(status.get(guard.verdict, "warn")
                                  if guard.verdict in ("PASS", "FAIL", "INCONCLUSIVE") else "")
        w.table(Table(["claim id", "claim", "expected", "observed", "verdict", "source"], table_rows,
                      title=GROUP_TITLES[g], row_status=row_status, max_chars_pdf=60))
        fails = [r for r in group_rows if r.verdict == "FAIL"]
        if fails:
            w.paragraph("FAIL, what the source says beside what was measured:")
            for r in fails:
                w.paragraph(f"{r.claim_id}: {fail_line(r)}")


def dataset_summary(ds: xr.Dataset, title: str) -> Table:
    rows = []
    for name, var in ds.data_vars.items():
        dims = ", ".join(f"{d} {ds.sizes[d]}" for d in var.dims) or "scalar"
        lo = hi = ""
        if var.dtype.kind in "fiu" and var.size:
            v = var.values.astype(float)
            if np.isfinite(v).any():
                lo, hi = np.nanmin(v), np.nanmax(v)
        desc = var.attrs.get("long_name") or var.attrs.get("description") or ""
        rows.append([name, dims, lo, hi, var.attrs.get("units", ""), desc])
    return Table(["variable", "dimensions", "min", "max", "units", "description"], rows, title=title,
                 max_chars_pdf=60)


def attrs_table(ds: xr.Dataset, title: str, skip=("claims_table", "plan", "study_toml", "criteria")) -> Table:
    rows = [[k, str(v)] for k, v in ds.attrs.items() if k not in skip]
    return Table(["attribute", "value"], rows, title=title, max_chars_pdf=150)


def _prefer(da: xr.DataArray, keep, prefs: dict):
    """``da`` reduced to the dims in ``keep`` by picking preferred values (else the first)."""
    sel, chosen = {}, {}
    for d in da.dims:
        if d in keep:
            continue
        values = [_plain(v) for v in da[d].values]
        pick = next((p for p in prefs.get(d, ()) if p in values), values[0])
        sel[d] = pick
        chosen[d] = pick
    return da.sel(sel), chosen


CONSISTENCY_PREFS = {"particle_set": ("box",), "layout": ("lattice",), "kernel": ("wendland-c2",),
                     "region": ("interior",), "norm": ("l2",), "field": ("p-even", "u-even")}


def consistency_section(w: ReportWriter, path: Path):
    from sphverify.io import read_dataset

    from sphverify.consistency import claim_rows

    w.heading("Operator consistency", 1)
    ds = read_dataset(path)
    try:
        claims = claim_rows(ds)
    except Exception as e:  # a dataset without the study's variables (another version)
        claims = None
        w.note(f"claims not computable from {path.name}: {type(e).__name__}: {e}")
    if claims:
        w.paragraph(f"Operator consistency study ({'quick' if ds.attrs.get('quick') else 'full'}): "
                    f"{ds.attrs.get('n_configurations', '?')} configurations. Orders are slopes of log error "
                    "against log h (O(1/h) is -1). Verdicts are computed from the dataset (the same rows as "
                    "page 1, by claim id: statement, source and tolerance in sphverify.claims).")
        w.table(Table(["claim id", "topic", "quantity", "observed", "expected", "verdict", "detail"],
                      [[r["id"], r["topic"], r["quantity"], r["observed"], r["expected"], r["verdict"],
                        r["detail"]] for r in claims],
                      title="Claims of the lecture against the measurements",
                      row_status=[{"PASS": "pass", "FAIL": "fail"}.get(r["verdict"], "warn") for r in claims],
                      max_chars_pdf=70))
    if "order" in ds and {"operator", "hdx"} <= set(ds["order"].dims):
        for region in (list(ds["region"].values) if "region" in ds["order"].dims else [None]):
            prefs = dict(CONSISTENCY_PREFS)
            if region is not None:
                prefs["region"] = (str(region),)
                if str(region) == "surface":
                    prefs["particle_set"] = ("slab", "disc", "box")
            keep = ("operator", "field", "hdx") if "field" in ds["order"].dims else ("operator", "hdx")
            da, chosen = _prefer(ds["order"], keep, prefs)
            hdx = [float(v) for v in da["hdx"].values]
            rows = []
            for op in da["operator"].values:
                fields = da["field"].values if "field" in da.dims else [None]
                for fname in fields:
                    v = da.sel(operator=op, **({"field": fname} if fname is not None else {})).values
                    if np.isfinite(v).any():
                        rows.append([str(op)] + ([str(fname)] if fname is not None else []) + list(v))
            if rows:
                cols = ["operator"] + (["field"] if "field" in da.dims else []) + [f"h/dx {x:g}" for x in hdx]
                w.table(Table(cols, rows, title="Fitted orders (error ~ h^p at fixed h/dx): "
                              + ", ".join(f"{k} {v}" for k, v in chosen.items())))
        if "error" in ds and "h" in ds.coords:
            with _style():
                fig = consistency_figure(ds)
            if fig is not None:
                w.figure(fig, "Operator errors against h at the largest h/dx.")
    w.table(dataset_summary(ds, "Dataset contents"))


def consistency_figure(ds):
    err = ds["error"]
    if not {"operator", "hdx", "resolution"} <= set(err.dims):
        return None
    regions = [str(r) for r in ds["region"].values] if "region" in err.dims else [None]
    hmax = float(ds["hdx"].max())
    fig = new_figure("Operator consistency: error against h", f"h/dx = {hmax:g}; per operator the first field it applies to")
    from matplotlib.lines import Line2D

    from .style import legend_outside, reference_slopes, series_style

    handles = {}
    for k, region in enumerate(regions):
        ax = fig.add_subplot(1, len(regions), k + 1)
        prefs = dict(CONSISTENCY_PREFS)
        if region is not None:
            prefs["region"] = (region,)
            if region == "surface":
                prefs["particle_set"] = ("slab", "disc", "box")
        da, chosen = _prefer(err.sel(hdx=hmax), ("operator", "field", "resolution"), prefs)
        h = hmax / da["resolution"].values.astype(float)
        n = 0
        xs, ys = [], []
        for op in da["operator"].values:
            fields = da["field"].values if "field" in da.dims else [None]
            for fname in fields:
                v = da.sel(operator=op, **({"field": fname} if fname is not None else {})).values
                if np.isfinite(v).sum() >= 2 and (v[np.isfinite(v)] > 0).all():
                    label = f"{op}" + (f" ({fname})" if fname is not None else "")
                    st = series_style(str(op), group="operator")  # one style per operator on every panel
                    ax.loglog(h, v, color=st["color"], ls=st["ls"], marker=st["marker"], ms=3.5)
                    handles.setdefault(label, Line2D([], [], color=st["color"], ls=st["ls"], marker=st["marker"],
                                                     ms=3.5, label=label))
                    xs.extend(h[np.isfinite(v)])
                    ys.extend(v[np.isfinite(v)])
                    n += 1
                    break
        if n:
            slopes = reference_slopes(ax, xs, ys, (1, 2))
            for hd in slopes:
                handles.setdefault(hd.get_label(), hd)
            tidy_log_axes(ax)
        ax.set_xlabel("smoothing length h (unit length)")
        ax.set_ylabel("operator error (field units)")
        ax.set_title(", ".join(f"{v}" for v in chosen.values()))
        if k == len(regions) - 1 and handles:  # one legend for the panels, outside the data
            legend_outside(ax, handles=list(handles.values()), fontsize=7)
    return fig


def stability_section(w: ReportWriter, path: Path):
    from sphverify.io import read_dataset

    w.heading("Time-step stability", 1)
    ds = read_dataset(path)
    if ds.attrs.get("definition"):
        w.paragraph(f"Definition: {ds.attrs['definition']}.")
    need = {"max_stable_cfl", "applicable", "at_bound"}
    if need <= set(ds.data_vars) and {"case", "scheme", "integrator", "viscosity", "diffusion"} <= set(ds.dims):
        cols = [(str(i), str(v)) for i in ds.integrator.values for v in ds.viscosity.values]
        for case in ds.case.values:
            rows = []
            for s in ds.scheme.values:
                for d in ds.diffusion.values:
                    x = ds.sel(case=case, scheme=s, diffusion=d)
                    if not bool(x["applicable"].any()):
                        continue
                    cells = []
                    for i, v in cols:
                        y = x.sel(integrator=i, viscosity=v)
                        m = float(y["max_stable_cfl"])
                        cells.append("-" if not int(y["applicable"]) else f">={m:g}" if int(y["at_bound"])
                                     else "none" if math.isnan(m) else f"{m:.3f}")
                    rows.append([f"{s} / {d}"] + cells)
            w.table(Table(["scheme / diffusion"] + [f"{i} / {v}" for i, v in cols], rows,
                          title=f"Largest stable CFL number: {case}",
                          note=">= b: stable at the integrator's accepted bound b; none: unstable at the lowest CFL probed."))
    else:
        w.table(dataset_summary(ds, "Dataset contents"))
    png = path.with_suffix(".png")
    if png.is_file():
        w.image(png, f"Stability ({png.name})")


def bench_section(w: ReportWriter, files: list[Path]):
    from sphverify.io import read_dataset

    w.heading("Benchmarks", 1)
    for path in files:
        w.heading(path.name, 2)
        ds = read_dataset(path)
        dims = ("resolution", "hdx", "threads")
        if {"ns_per_pair", "particle_steps_per_s"} <= set(ds.data_vars) and set(dims) <= set(ds["ns_per_pair"].dims):
            cols = [v for v in ("n_particles", "pairs", "ns_per_pair", "ns_per_pair_per_core", "step_s",
                                "particle_steps_per_s") if v in ds]
            rows = []
            for res in ds.resolution.values:
                for hdx in ds.hdx.values:
                    for nt in ds.threads.values:
                        s = ds.sel(resolution=res, hdx=hdx, threads=nt)
                        rows.append([_plain(res), _plain(hdx), _plain(nt)] + [float(s[c]) for c in cols])
            w.table(Table(["resolution", "h/dx", "threads"] + cols, rows, title="Solver cost",
                          note=(f"cached process start + first RHS: {float(ds['cached_start_s']):.2f} s"
                                if "cached_start_s" in ds else "")))
            with _style():
                fig = new_figure(f"Benchmark {path.name}", ", ".join(f"{k} {ds.attrs[k]}" for k in
                                                                     ("case", "scheme", "viscosity", "integrator") if k in ds.attrs))
                for k, (var, label) in enumerate((("particle_steps_per_s", "particle-steps per second"),
                                                  ("ns_per_pair", "ns per neighbour pair (one RHS)"))):
                    from .style import legend_outside, series_style

                    ax = fig.add_subplot(1, 2, k + 1)
                    for hdx in ds.hdx.values:
                        for nt in ds.threads.values:
                            y = ds[var].sel(hdx=hdx, threads=nt)
                            label = f"h/dx {fmt(_plain(hdx))}, {fmt(_plain(nt))} thread(s)"
                            st = series_style(label, group="bench")
                            ax.plot(ds.resolution.values, y.values, color=st["color"], ls=st["ls"],
                                    marker=st["marker"], label=label)
                    ax.set_xscale("log")
                    _data_ticks(ax, ds.resolution.values, "")
                    ax.set_xlabel("resolution (particles per unit length)")
                    ax.set_ylabel(label)
                    ax.set_title(label)
                    legend_outside(ax)
            w.figure(fig)
        else:
            w.table(dataset_summary(ds, "Dataset contents"))
        if ds.attrs:
            w.table(attrs_table(ds, "Attributes"))


def pareto_front_table(ds: xr.Dataset) -> Table | None:
    """The runs flagged ``on_front`` (a work-precision dataset of sphverify.workprecision),
    cheapest first per leading coordinate; None when the dataset has no such flag."""
    if not {"on_front", "error", "run_time_s"} <= set(ds.data_vars):
        return None
    dims = list(ds["on_front"].dims)
    extra = [v for v in ("n_particles", "n_steps", "status") if v in ds and list(ds[v].dims) == dims]
    rows = []
    flags = ds["on_front"].values
    for index in np.ndindex(flags.shape):
        if flags[index] == 1:
            point = [_plain(ds[d].values[i]) for d, i in zip(dims, index)]
            rows.append(point + [float(ds["error"].values[index]), float(ds["run_time_s"].values[index])]
                        + [_plain(ds[v].values[index]) for v in extra])
    rows.sort(key=lambda r: (str(r[0]), r[len(dims) + 1]))
    return Table(dims + ["error", "run_time_s"] + extra, rows, title="Pareto front (non-dominated runs)",
                 note="Cost: wall time of the run loop; a run is on the front when no other run is both at most "
                      "as expensive and at most as inaccurate.")


def workprecision_section(w: ReportWriter, folder: Path):
    from sphverify.io import read_dataset

    w.heading("Work-precision studies", 1)
    for path in sorted(folder.glob("*.nc")):
        w.heading(path.name, 2)
        ds = read_dataset(path)
        if ds.attrs.get("description"):
            w.paragraph(str(ds.attrs["description"]))
        front = pareto_front_table(ds)
        if front is not None:
            w.table(front)
        w.table(dataset_summary(ds, "Dataset contents"))
    for png in sorted(folder.glob("*.png")):
        w.image(png, f"Work-precision ({png.name})")
