"""The results layer: where results live, and the one run-record type every reader uses.

Layout (relative to the working directory; the Makefile uses the same paths, which
``tests/test_results.py`` checks)::

    reports/studies/<study>/runs/<case>__<axis>-<value>...nc   one file per run
    reports/studies/<study>/combined.nc                       the study's combined dataset
    reports/studies/<study>/convergence.csv                   fitted orders per path
    reports/consistency/consistency.nc (quick), consistency_full.nc (make verify)
    reports/stability/stability.nc, reports/bench/*.nc, reports/workprecision/*.nc
    reports/index.html, reports/report.pdf

``RunRecord`` is what ``check``, the verdicts and the report read of a run, from a run file
(``run_from_dataset``) or from a combined dataset (``runs_from_combined``); ``config_dict`` is
the one parser of a resolved configuration's JSON (``RunConfig.resolved()``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPORTS_DIR = Path("reports")
STUDIES_DIR = REPORTS_DIR / "studies"
RUNS_DIR = "runs"
COMBINED_FILE = "combined.nc"
CONVERGENCE_FILE = "convergence.csv"
LOCK_FILE = ".sweep.lock"
CONSISTENCY_QUICK = REPORTS_DIR / "consistency" / "consistency.nc"
CONSISTENCY_FULL = REPORTS_DIR / "consistency" / "consistency_full.nc"
STABILITY_FILE = REPORTS_DIR / "stability" / "stability.nc"
BENCH_DIR = REPORTS_DIR / "bench"
WORKPRECISION_DIR = REPORTS_DIR / "workprecision"
HTML_FILE = "index.html"
PDF_FILE = "report.pdf"

STATUS_NOT_IN_STUDY = "not_in_study"  # a grid cell of a combined dataset that is no run of the study
STATUS_MISSING = "missing"  # a run of the study without a readable file


def config_dict(config_json: str) -> dict:
    """A resolved configuration JSON as a dict (empty for an empty string); a value that is not
    a JSON object (a fake or damaged dataset) is a ConfigError, not a traceback."""
    from sphverify.config import ConfigError

    if not config_json:
        return {}
    try:
        d = json.loads(config_json)
    except ValueError:
        raise ConfigError(f"config: {str(config_json)[:40]!r} is not a run configuration (not valid JSON); "
                          "the dataset was not written by sphverify or was edited") from None
    if not isinstance(d, dict):
        raise ConfigError(f"config: {str(config_json)[:40]!r} is not a run configuration (not a JSON object)")
    return d


def flat_config(config_json: str) -> dict:
    """A resolved configuration JSON as one flat dict (the case parameters merged in)."""
    d = config_dict(config_json)
    return {**{k: v for k, v in d.items() if k != "case_params"}, **d.get("case_params", {})}


@dataclass
class RunRecord:
    """One run as the readers see it: its identity, status, flat configuration and scalars
    (``final_<series>``, summaries, costs), its point on the study's axes and its file."""

    label: str
    case: str
    status: str
    error: str
    config: dict
    scalars: dict
    point: dict = field(default_factory=dict)
    run_file: Path | None = None


def run_scalars(ds) -> dict:
    """The scalar metrics of one run dataset: ``final_<var>`` for each time series (its last
    recorded value), the 0-d summaries, ``energy_residual_max``, ``wall_time_s``, ``run_time_s``,
    ``n_particles``, ``n_steps``. A failed run without data has only the attributes (NaN)."""
    out = {}
    for name, var in ds.data_vars.items():
        if var.dims == ("time",):
            out[f"final_{name}"] = float(var.values[-1]) if var.size else math.nan
        elif var.ndim == 0:
            out[name] = float(var.values)
    if "energy_balance_residual" in ds and ds.energy_balance_residual.size:
        out["energy_residual_max"] = float(np.nanmax(np.abs(ds.energy_balance_residual.values)))
    for key in ("wall_time_s", "run_time_s", "n_particles", "n_steps"):
        out[key] = float(ds.attrs.get(key, math.nan))
    return out


def run_error_text(ds) -> str:
    """Why a run failed: the error message, or the diagnosis of an unstable run."""
    if ds.attrs.get("error"):
        return str(ds.attrs["error"])
    failure = ds.attrs.get("failure", "{}")
    return "" if failure in ("{}", "", None) else str(failure)


def run_from_dataset(ds, label: str, run_file=None) -> RunRecord:
    """A run dataset (``sphverify run`` / one file of a sweep) as a RunRecord."""
    config = flat_config(ds.attrs.get("config", ""))
    return RunRecord(label=label, case=str(ds.attrs.get("case", config.get("case", ""))),
                     status=str(ds.attrs.get("status", "error")), error=run_error_text(ds), config=config,
                     scalars=run_scalars(ds), point={"run": label}, run_file=run_file)


def _plain(v):
    """A numpy scalar as the Python value it stands for."""
    return v.item() if isinstance(v, np.generic) else v


def runs_from_combined(combined, folder=None) -> list[RunRecord]:
    """Every run of a combined dataset (grid cells that are no run of the study are skipped;
    missing runs are kept, with status "missing", so that a threshold on them fails).
    ``folder``: the study folder, to resolve each run's file."""
    status = combined["status"]
    dims = status.dims
    scalar_names = [k for k in combined.data_vars if combined[k].dims == dims and combined[k].dtype.kind in "fiu"]
    records = []
    for index in np.ndindex(status.shape):
        st = str(status.values[index])
        if st == STATUS_NOT_IN_STUDY:
            continue
        point = {d: _plain(combined[d].values[i]) for d, i in zip(dims, index)}
        rf = str(combined["run_file"].values[index]) if "run_file" in combined else ""
        label = rf or ", ".join(f"{k}={v}" for k, v in point.items())
        config = flat_config(str(combined["config"].values[index])) if "config" in combined else {}
        records.append(RunRecord(label=Path(label).stem, case=str(config.get("case", combined.attrs.get("case", ""))),
                                 status=st, error=str(combined["error"].values[index]) if "error" in combined else "",
                                 config=config, scalars={k: float(combined[k].values[index]) for k in scalar_names},
                                 point=point, run_file=Path(folder) / rf if (folder is not None and rf) else None))
    return records
