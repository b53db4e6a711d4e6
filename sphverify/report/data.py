"""Reading a study for the report: run records, time series, derived metrics and the settings
of its convergence analysis."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np
import xarray as xr

from sphverify.results import RunRecord

from .common import MAX_CONVERGENCE_PANELS, _json


# a run as the report reads it: the results layer's record
RunInfo = RunRecord


@dataclass
class StudyData:
    name: str
    path: Path
    combined: xr.Dataset | None
    case: str
    axes: list
    fixed: dict
    settings: dict
    description: str
    runs: list = field(default_factory=list)
    _series: dict = field(default_factory=dict)
    _case: object = None
    _case_loaded: bool = False

    def ok_runs(self):
        return [r for r in self.runs if r.status == "ok"]

    @property
    def case_object(self):
        """The study's case (its units, metrics and report figure), or None when it cannot be
        loaded (a user case file that moved)."""
        if not self._case_loaded:
            from sphverify.cases import load_case

            spec = (self.combined.attrs.get("case_spec") if self.combined is not None else None) or self.case
            try:
                self._case = load_case(spec)
            except (ValueError, OSError):
                self._case = None
            self._case_loaded = True
        return self._case

    def series(self, run: RunInfo) -> xr.Dataset | None:
        """The run's time series (and 0-d summaries) with physical time, from its run file, or
        from the combined dataset when the file is gone."""
        key = json.dumps(run.point, sort_keys=True, default=str)
        if key not in self._series:
            self._series[key] = self._load_series(run)
        return self._series[key]

    def _load_series(self, run):
        if run.run_file is not None and run.run_file.is_file():
            try:
                with xr.open_dataset(run.run_file) as ds:
                    keep = [v for v in ds.data_vars if ds[v].dims == ("time",) or ds[v].ndim == 0]
                    if "time" in ds.dims and keep:
                        return ds[keep].load()
            except Exception:  # unreadable: fall back to the combined dataset
                pass
        c = self.combined
        if c is None or "time" not in c.dims:
            return None
        sel = c.sel({k: v for k, v in run.point.items()})
        names = [v for v in c.data_vars if c[v].dims == tuple(self.axes) + ("time",)]
        if not names:
            return None
        t_end = float(sel["t_end"]) if "t_end" in sel else float(run.config.get("t_end", 1.0))
        ds = xr.Dataset({k: ("time", sel[k].values) for k in names},
                        coords={"time": sel["time_normalised"].values * t_end if "time_normalised" in sel.coords
                                else sel["time"].values * t_end})
        ds = ds.dropna("time", how="all")
        return ds if ds.sizes.get("time", 0) else None


def load_study_data(path: Path) -> StudyData:
    """A study folder (``combined.nc`` and ``runs/``) as StudyData."""
    from sphverify.io import read_dataset
    from sphverify.results import COMBINED_FILE, RUNS_DIR, runs_from_combined, run_from_dataset

    combined_path = path / COMBINED_FILE
    if combined_path.is_file():
        from sphverify.integrity import read_combined

        c = read_combined(combined_path)  # refused when edited, damaged or stale
        axes = list(_json(c.attrs.get("axes"), [d for d in c["status"].dims]))
        data = StudyData(name=str(c.attrs.get("study", path.name)), path=path, combined=c,
                         case=str(c.attrs.get("case", "")), axes=axes, fixed=_json(c.attrs.get("fixed"), {}),
                         settings=_json(c.attrs.get("convergence"), {}) or {},
                         description=str(c.attrs.get("description", "")))
        data.runs.extend(runs_from_combined(c, folder=path))
        return data
    # no combined dataset (a sweep still running or interrupted): the run files alone
    files = sorted((path / RUNS_DIR).glob("*.nc"))
    data = StudyData(name=path.name, path=path, combined=None, case="", axes=[], fixed={}, settings={},
                     description="")
    for f in files:
        try:
            ds = read_dataset(f)
        except (FileNotFoundError, ValueError) as e:
            data.runs.append(RunRecord(label=f.stem, case="", status="missing", error=str(e), config={}, scalars={},
                                       point={"run": f.stem}, run_file=f))
            continue
        run = run_from_dataset(ds, f.stem, run_file=f)
        data.case = data.case or run.case
        data.runs.append(run)
    return data


def with_derived(c: xr.Dataset) -> xr.Dataset:
    """A copy of a combined dataset with the derived metrics (module docstring)."""
    c = c.copy()
    for ratio, name in (("decay_rate_ratio", "decay_rate_error"), ("frequency_ratio", "frequency_error"),
                        ("decay_rate_elevation_ratio", "decay_rate_elevation_error")):
        if ratio in c and name not in c:
            c[name] = np.abs(c[ratio] - 1.0)
    if "n_particles" in c and "n_steps" in c and "particle_steps" not in c:
        c["particle_steps"] = c["n_particles"] * c["n_steps"]
    return c


def has_metric(c: xr.Dataset, metric: str) -> bool:
    return (metric in c and "time" not in c[metric].dims) or f"final_{metric}" in c


def representative_run(study: StudyData) -> RunInfo | None:
    """The ok run with the most particles (first of equals in grid order); an unstable or
    failed run with data when none is ok."""
    for pool in (study.ok_runs(), [r for r in study.runs if r.run_file is not None and r.status == "unstable"]):
        if pool:
            n = [r.scalars.get("n_particles", math.nan) for r in pool]
            n = [x if math.isfinite(x) else -1 for x in n]
            return pool[int(np.argmax(n))]
    return None


def convergence_metrics(study: StudyData, c: xr.Dataset) -> list[str]:
    out = []
    if study.settings.get("metric"):
        out.append(study.settings["metric"])
    declared = tuple(getattr(study.case_object, "report_metrics", ()) or ())
    out += list(declared)
    if not declared:  # a case that declares none: every error metric it recorded
        out += sorted(k[len("final_"):] for k in c.data_vars if k.startswith("final_") and "error" in k)
    seen = []
    for m in out:
        if m not in seen and has_metric(c, m) and _has_positive_ok_value(c, m):
            seen.append(m)
    return seen[:MAX_CONVERGENCE_PANELS]


def _has_positive_ok_value(c, metric) -> bool:
    """A log-log convergence panel needs at least one ok run with a finite positive value
    (otherwise the metric gets no empty panel: the run table shows why)."""
    from sphverify.convergence import metric_values

    v = metric_values(c, metric).values
    return bool(np.any(np.isfinite(v) & (v > 0)))


def expected_order(study: StudyData, metric: str):
    if metric == study.settings.get("metric") and study.settings.get("expected_order") is not None:
        return float(study.settings["expected_order"])
    try:
        from sphverify.cases import load_case

        case = load_case(study.combined.attrs.get("case_spec", study.case) if study.combined is not None else study.case)
        value = getattr(case, "expected_order", {}).get(metric)
        return float(value) if value is not None else None
    except Exception:
        return None


def fit_settings(study: StudyData, metric: str) -> dict:
    """``convergence_table`` keywords for ``metric``: the study's own claim (its asymptotic range,
    tolerances and orders, ``sphverify.convergence.fit_options``) on its metric; the case's
    expected order on the others, over the study's asymptotic range (else the detected range)."""
    from sphverify.convergence import fit_options

    if metric == study.settings.get("metric"):
        # the study's claim, exactly as the verdict table reads it (one verdict per claim)
        return fit_options(study.settings)
    # another metric: its fit is shown, its verdict is the case expectation's row (if any). The
    # asymptotic range is the study's statement about its resolutions, so it holds for every
    # metric: with detection instead, a metric whose finest point looks saturated was fitted on
    # two points although the study declares all three asymptotic
    fit_range = fit_options(study.settings)["fit_range"]
    out = {"fit_range": fit_range} if fit_range else {}
    out["expected_order"] = None
    return out


def against_axis(study: StudyData) -> str | None:
    against = study.settings.get("against", "resolution")
    if against in study.axes and study.combined is not None and study.combined.sizes.get(against, 0) >= 2:
        return against
    return None


