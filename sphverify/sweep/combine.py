"""Combining a study's run files into ``combined.nc`` (one dimension per swept axis plus time,
per-run scalars, status and provenance, CF metadata)."""
from __future__ import annotations

import json
import numpy as np

from sphverify.results import run_error_text, run_scalars  # noqa: F401 (re-exported)
from sphverify.integrity import RUN_HASHES_ATTR, file_hash
from sphverify.io import read_dataset
from sphverify.provenance import provenance
import xarray as xr

from .study import PlannedRun, RUNS_DIR, STATUS_MISSING, STATUS_NOT_IN_STUDY, Study, run_path


def _axis_coordinate(values):
    unique = sorted(set(values))
    return np.array(unique, dtype=object if isinstance(unique[0], str) else None)


def run_string(combined: xr.Dataset, point: dict, variable: str = "status") -> str:
    """A string variable (status, error, config, run_file) of the run at ``point``."""
    return str(combined[variable].sel(point).values)


def combine_study(study: Study, runs: list[PlannedRun]) -> xr.Dataset:
    """Read every run file of the study and assemble the combined dataset (module docstring);
    runs without a file are recorded with status "missing"."""
    run_hashes = {}
    coords = {a: _axis_coordinate([r.point[a] for r in runs]) for a in study.axes}
    shape = tuple(len(coords[a]) for a in study.axes)
    n_grid = max(r.config.n_outputs for r in runs)
    grid = np.linspace(0.0, 1.0, n_grid + 1)
    t_ends = sorted({float(r.config.t_end) for r in runs})

    series, scalars = {}, {}
    strings = {k: np.full(shape, "", dtype=object) for k in ("status", "error", "config", "run_file", "git_commit",
                                                              "code_key")}
    strings["status"][...] = STATUS_NOT_IN_STUDY
    t_end = np.full(shape, np.nan)
    for run in runs:
        index = tuple(int(np.flatnonzero(coords[a] == run.point[a])[0]) for a in study.axes)
        path = run_path(study, run)
        t_end[index] = run.config.t_end
        strings["run_file"][index] = f"{RUNS_DIR}/{path.name}"
        strings["config"][index] = json.dumps(run.config.resolved(), sort_keys=True)
        try:
            digest = file_hash(path) if path.is_file() else None
            ds = read_dataset(path)
        except (FileNotFoundError, ValueError) as e:
            strings["status"][index] = STATUS_MISSING
            strings["error"][index] = str(e)
            continue
        run_hashes[f"{RUNS_DIR}/{path.name}"] = digest
        strings["status"][index] = str(ds.attrs.get("status", "error"))
        strings["error"][index] = run_error_text(ds)
        strings["config"][index] = str(ds.attrs.get("config", strings["config"][index]))
        strings["git_commit"][index] = str(ds.attrs.get("git_commit", "unknown"))
        strings["code_key"][index] = str(ds.attrs.get("code_key", "unknown"))
        for name, value in run_scalars(ds).items():
            scalars.setdefault(name, np.full(shape, np.nan))[index] = value
        # an output is at the step nearest its requested time (docs/output_timing.md): within
        # half a step of its grid point, it is put there as recorded, and output_time says when
        snap = 0.5 * float(ds.attrs.get("dt", 0.0)) / run.config.t_end * n_grid * (1 + 1e-9)
        recorded = {"output_time": ds["time"]} if "time" in ds.coords and ds["time"].size else {}
        for name, var in {**ds.data_vars, **recorded}.items():
            if var.dims == ("time",) and var.size:
                values = _on_normalised_grid(ds["time"].values / run.config.t_end, var.values, grid, n_grid, snap)
                series.setdefault(name, np.full(shape + (grid.size,), np.nan))[index] = values

    dims = study.axes
    data = {k: (dims + ("time",), v) for k, v in series.items()}
    data.update({k: (dims, v) for k, v in scalars.items()})
    data.update({k: (dims, v) for k, v in strings.items()})
    if "t_end" not in dims:  # a swept t_end is a coordinate already
        data["t_end"] = (dims, t_end)
    # one t_end: time in the case's unit (the normalised time under its own name); several:
    # the normalised time is the only common axis, each run's end time is t_end
    single = len(t_ends) == 1
    combined = xr.Dataset(data, coords={**coords, "time": grid * t_ends[0] if single else grid})
    combined = combined.assign_coords(time_normalised=("time", grid))
    label_combined(combined, study.case, single)
    if "output_time" in combined:
        combined["output_time"].attrs.update(long_name="time of the step recorded at this output",
                                             units=study.case.units.get("time", "unknown"))
    combined.attrs.update(_combined_attrs(study))
    ran = strings["status"] != STATUS_NOT_IN_STUDY
    commits = sorted({c for c in strings["git_commit"][ran] if c})
    keys = sorted({c for c in strings["code_key"][ran] if c})
    combined.attrs.update(run_git_commits=json.dumps(commits), run_code_keys=json.dumps(keys),
                          mixed_provenance="yes" if len(keys) > 1 or len(commits) > 1 else "no")
    # the run files it was built from, so that a reader can tell a combination whose runs
    # changed since (sphverify.integrity.read_combined)
    combined.attrs[RUN_HASHES_ATTR] = json.dumps(run_hashes, sort_keys=True)
    add_spread(combined, getattr(study, "perturbation", None))
    return combined


SPREAD_SUFFIX = "_spread"
NOT_RESULTS = ("wall_time_s", "run_time_s")  # costs under the load of the moment: no spread


def add_spread(combined: xr.Dataset, perturbation: dict | None) -> xr.Dataset:
    """With a perturbation axis (``[perturbation]`` of the study): ``<scalar>_spread``, the
    range max - min of every per-run scalar over the axis' values (NaN unless every member is
    ok), beside the scalar itself, and the axis in the ``perturbation`` attribute."""
    if not perturbation:
        return combined
    axis = perturbation["axis"]
    combined.attrs["perturbation"] = json.dumps(perturbation)
    ok = (combined["status"] == "ok").all(axis)
    for name in [k for k, v in combined.data_vars.items() if axis in v.dims and "time" not in v.dims
                 and v.dtype.kind == "f" and k not in NOT_RESULTS]:
        values = combined[name]
        spread = (values.max(axis) - values.min(axis)).where(ok)
        combined[name + SPREAD_SUFFIX] = spread
        long_name = combined[name].attrs.get("long_name", name)
        combined[name + SPREAD_SUFFIX].attrs.update(
            long_name=f"spread (max - min) of {long_name} over {axis} = {perturbation['values']}",
            units=combined[name].attrs.get("units", "1"))
    return combined


STRING_VARIABLES = {"status": "run status (ok, unstable, error, nan-metric, missing, not_in_study)",
                    "error": "error message or failure diagnosis of the run",
                    "config": "resolved run configuration (JSON)", "run_file": "the run's file, relative to the study",
                    "git_commit": "git commit the run was computed at",
                    "code_key": "hash of solver, result-shaping harness and case sources of the run"}


AXIS_ATTRS = {"resolution": ("particles per unit length", "length"), "hdx": ("smoothing length over spacing h/dx", "1")}


def label_combined(combined: xr.Dataset, case, physical_time: bool) -> xr.Dataset:
    """CF-style ``long_name`` and ``units`` on every variable and coordinate of a combined
    dataset (the case's declarations; strings and option axes are dimensionless, "1")."""
    unit_time = case.units.get("time", "unknown")
    for name in combined.variables:
        if name == "time":
            combined[name].attrs.update(long_name="time" if physical_time else "normalised time t / t_end",
                                        units=unit_time if physical_time else "1")
        elif name == "time_normalised":
            combined[name].attrs.update(long_name="normalised time t / t_end", units="1")
        elif name in STRING_VARIABLES:
            combined[name].attrs.update(long_name=STRING_VARIABLES[name], units="1")
        elif name in AXIS_ATTRS:
            long_name, kind = AXIS_ATTRS[name]
            unit = case.units.get(kind, kind)
            combined[name].attrs.update(long_name=long_name, units=f"1/{unit}" if kind == "length" else unit)
        elif name in combined.dims and combined[name].dtype.kind in "OUS":
            combined[name].attrs.update(long_name=f"run option {name}", units="1")
        else:
            combined[name].attrs.update(case.variable_attrs(name))
    return combined


def _on_normalised_grid(s, values, grid, n_grid, snap=1e-6):
    """``values`` at normalised times ``s`` interpolated onto ``grid`` (NaN outside the
    recorded range); times within ``snap`` grid intervals of a grid point (at least 1e-6; the
    combiner passes half the run's step) are snapped to it, so that an output taken at the
    step nearest its grid time gives its recorded value exactly, not an interpolant."""
    k = np.round(s * n_grid)
    s = np.where(np.abs(s * n_grid - k) < max(snap, 1e-6), k / n_grid, s)
    return np.interp(grid, s, values, left=np.nan, right=np.nan)


def _combined_attrs(study: Study) -> dict:
    prov = provenance()
    prov.pop("threads")
    return {
        "study": study.name,
        "description": study.description,
        "case": study.case.name,
        "case_spec": study.case_spec,
        "axes": json.dumps(list(study.axes)),
        "fixed": json.dumps(study.fixed, sort_keys=True),
        "convergence": json.dumps(study.convergence) if study.convergence else "",
        "study_toml": study.text,
        "metric_kinds": json.dumps(getattr(study.case, "metric_kinds", {}), sort_keys=True),
        "time_grid": "normalised: time = t / t_end, series interpolated (exact where output times coincide)",
        **prov,
    }
