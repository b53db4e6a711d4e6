"""The solver-neutral particle format (docs/particle_format.md): one netCDF file per run,
dimensions ``time`` and ``particle``, one variable per particle field, the case and its
parameters as global attributes.

``ParticleRun`` is what every reader returns and what ``sphverify score`` judges; it holds the
fields in the case's own (non-dimensional) units: a file whose quantities are in other units
says so by ``length_scale``, ``time_scale`` and ``density_scale`` (the case's unit of length,
time and density expressed in the file's units), which ``to_case_units`` divides out.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sphverify.config import ConfigError

FORMAT_NAME = "sphverify-particles"
FORMAT_VERSION = "1"

# field -> (long name, unit kind, dimensions in (length, time, density) powers)
FIELDS = {
    "x": ("particle position, x", "length", (1, 0, 0)),
    "y": ("particle position, y", "length", (1, 0, 0)),
    "u": ("particle velocity, x component", "speed", (1, -1, 0)),
    "v": ("particle velocity, y component", "speed", (1, -1, 0)),
    "p": ("pressure (gauge: without a background pressure)", "pressure", (2, -2, 1)),
    "rho": ("density", "density", (0, 0, 1)),
    "m": ("particle mass per unit depth", "mass", (2, 0, 1)),
    "V": ("particle volume per unit depth (area)", "area", (2, 0, 0)),
}
REQUIRED_FIELDS = ("x", "y")
# what every reader knows about a field beyond its name: the words of other codes' outputs
ALIASES = {"x": ("x", "pos_x", "position_x"), "y": ("y", "pos_y", "position_y"),
           "u": ("u", "vx", "vel_x", "velocity_x"), "v": ("v", "vy", "vel_y", "velocity_y"),
           "p": ("p", "pressure", "press"), "rho": ("rho", "density", "rhop", "dens"),
           "m": ("m", "mass"), "V": ("V", "volume", "vol")}

# global attributes: required ones name the case and the run's place on a study's axes
REQUIRED_ATTRS = {"case": "the sphverify case the run is of (e.g. taylor-green)",
                  "code_name": "the code that produced the particles (e.g. PySPH)",
                  "code_version": "its version",
                  "scheme": "the scheme's label (e.g. edac, wcsph, 5)",
                  "resolution": "particles per unit length of the case (1/dx in the case's units)"}
OPTIONAL_ATTRS = {"hdx": "smoothing length over particle spacing h/dx",
                  "kernel": "smoothing kernel", "integrator": "time integrator",
                  "viscosity": "viscous term", "eos": "equation of state",
                  "run_time_s": "wall-clock seconds of the code's time loop",
                  "process_time_s": "wall-clock seconds of the code's whole process",
                  "n_steps": "number of time steps", "dt": "time step (case units)",
                  "length_scale": "the case's length unit in the file's units (default 1)",
                  "time_scale": "the case's time unit in the file's units (default 1)",
                  "density_scale": "the case's density unit in the file's units (default 1)",
                  "code_command": "the command that produced the run",
                  "converted_from": "what the file was converted from"}
# case parameters are attributes too, under their option names (re, mach, ...)


class ParticleFormatError(ConfigError):
    """An input the format or the case cannot judge (one line naming what is missing)."""


@dataclass
class ParticleRun:
    """One run's particles: ``times`` (T,), ``fields`` name -> (T, N) arrays, global ``attrs``;
    ``source`` says where it was read from."""

    times: np.ndarray
    fields: dict
    attrs: dict = field(default_factory=dict)
    source: str = ""

    @property
    def n_particles(self) -> int:
        return int(self.fields["x"].shape[1])

    def has(self, name) -> bool:
        return name in self.fields


def unit_strings(case) -> dict:
    """The unit text of each field kind in ``case``'s units (mass and area per unit depth)."""
    u = case.units
    length, density = u.get("length", "1"), u.get("density", "1")
    return {"length": length, "speed": u.get("speed", "1"), "pressure": u.get("pressure", "1"),
            "density": density, "mass": f"{density} {length}^2 per unit depth", "area": f"{length}^2 per unit depth"}


def _scales(attrs) -> tuple[float, float, float]:
    out = []
    for key in ("length_scale", "time_scale", "density_scale"):
        value = attrs.get(key, 1.0)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ParticleFormatError(f"attribute {key}: {value!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise ParticleFormatError(f"attribute {key}: {value!r} must be a positive number")
        out.append(value)
    return tuple(out)


def to_case_units(run: ParticleRun) -> ParticleRun:
    """The run with every field and the times divided by its scales (the scale attributes
    removed; ``converted_scales`` records them)."""
    ls, ts, ds = _scales(run.attrs)
    if (ls, ts, ds) == (1.0, 1.0, 1.0):
        return run
    fields = {k: v / (ls ** FIELDS[k][2][0] * ts ** FIELDS[k][2][1] * ds ** FIELDS[k][2][2])
              for k, v in run.fields.items()}
    attrs = {k: v for k, v in run.attrs.items() if k not in ("length_scale", "time_scale", "density_scale")}
    attrs["converted_scales"] = json.dumps({"length_scale": ls, "time_scale": ts, "density_scale": ds})
    if "dt" in attrs:
        attrs["dt"] = float(attrs["dt"]) / ts
    return ParticleRun(times=np.asarray(run.times, float) / ts, fields=fields, attrs=attrs, source=run.source)


# --------------------------------------------------------------------------------------------
# Writer and reader of the format


def to_dataset(run: ParticleRun, case=None):
    """The run as an xarray Dataset in the format (CF ``long_name``/``units`` on each variable)."""
    import xarray as xr

    units = unit_strings(case) if case is not None else {}
    data = {}
    for name, values in run.fields.items():
        long_name, kind, _ = FIELDS[name]
        data[name] = (("time", "particle"), np.asarray(values, float),
                      {"long_name": long_name, "units": units.get(kind, kind)})
    ds = xr.Dataset(data, coords={"time": ("time", np.asarray(run.times, float),
                                           {"long_name": "time", "units": (case.units.get("time", "time")
                                                                           if case is not None else "time")})})
    attrs = {"Conventions": "CF-1.8", "particle_format": FORMAT_NAME, "particle_format_version": FORMAT_VERSION}
    for k, v in run.attrs.items():
        attrs[k] = v if isinstance(v, (int, float, str)) and not isinstance(v, bool) else json.dumps(v)
    ds.attrs.update(attrs)
    return ds


def write_particles(run: ParticleRun, path, case=None) -> Path:
    """Write ``run`` in the format to ``path`` (atomically)."""
    from sphverify.io import write_dataset

    return write_dataset(to_dataset(run, case), path)


def read_particles_netcdf(path) -> ParticleRun:
    """A netCDF file of the format (fields by name or by one of their ``ALIASES``)."""
    import xarray as xr

    try:
        with xr.open_dataset(path) as ds:
            ds = ds.load()
    except Exception as e:
        raise ParticleFormatError(f"{path}: not a readable netCDF file ({type(e).__name__})") from None
    if "snapshot" in ds.dims and "particle" in ds.dims and "time" in ds.dims and "snapshot_time" in ds.variables:
        return _from_run_dataset(ds, path)
    if "time" not in ds.dims or "particle" not in ds.dims:
        raise ParticleFormatError(f"{path}: needs dimensions time and particle (has {', '.join(map(str, ds.dims))})")
    fields = {}
    for name, aliases in ALIASES.items():
        for alias in aliases:
            if alias in ds.data_vars:
                fields[name] = np.asarray(ds[alias].transpose("time", "particle").values, float)
                break
    times = np.asarray(ds["time"].values, float) if "time" in ds.variables else np.arange(ds.sizes["time"], float)
    return ParticleRun(times=times, fields=fields, attrs=dict(ds.attrs), source=str(path))


# --------------------------------------------------------------------------------------------
# Checks a run must pass before any metric is computed


def check_structure(run: ParticleRun):
    """Fields present and finite with one shape, times finite and increasing from >= 0, more
    than t = 0 alone. ParticleFormatError naming the first problem."""
    where = run.source or "input"
    missing = [f for f in REQUIRED_FIELDS if f not in run.fields]
    if missing:
        raise ParticleFormatError(f"{where}: missing field(s) {', '.join(missing)} "
                                  f"({'; '.join(FIELDS[f][0] for f in missing)}); every case needs the positions")
    times = np.asarray(run.times, float)
    if times.ndim != 1 or times.size == 0:
        raise ParticleFormatError(f"{where}: time: no output times")
    shape = (times.size, run.fields["x"].shape[1] if run.fields["x"].ndim == 2 else -1)
    for name, values in run.fields.items():
        if np.shape(values) != shape or shape[1] < 1:
            raise ParticleFormatError(f"{where}: field {name}: shape {np.shape(values)}, expected (time, particle) = "
                                      f"{shape}; every output needs the same particles")
        if not np.all(np.isfinite(values)):
            t_bad = times[np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0]]
            raise ParticleFormatError(f"{where}: field {name}: non-finite values at t = {t_bad:g}")
    if not np.all(np.isfinite(times)):
        raise ParticleFormatError(f"{where}: time: non-finite output times")
    if times[0] < 0:
        raise ParticleFormatError(f"{where}: time: starts at {times[0]:g}; the cases start at t = 0")
    if np.any(np.diff(times) <= 0):
        k = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise ParticleFormatError(f"{where}: time: not increasing ({times[k]:g} then {times[k + 1]:g})")
    if times[-1] <= 0:
        raise ParticleFormatError(f"{where}: time: only t = 0; the case judges a run by its state after t = 0")
    for name in ("m", "V", "rho"):
        if name in run.fields and np.any(run.fields[name] <= 0):
            raise ParticleFormatError(f"{where}: field {name}: values <= 0 ({FIELDS[name][0]} must be positive)")


def _from_run_dataset(ds, path) -> ParticleRun:
    """The particle snapshots of a ``sphverify run --snapshots N`` dataset (x, y, u, v,
    pressure, rho; no mass: the metrics that need it are left out), with its case, scheme,
    resolution, h/dx and case parameters from its configuration."""
    fields = {name: np.asarray(ds[var].transpose("snapshot", "particle").values, float) for name, var in
              (("x", "x"), ("y", "y"), ("u", "u"), ("v", "v"), ("p", "pressure"), ("rho", "rho")) if var in ds}
    config = json.loads(ds.attrs.get("config", "{}") or "{}")
    attrs = {"case": ds.attrs.get("case"), "code_name": "sphverify", "code_version": ds.attrs.get("sphverify_version"),
             "scheme": str(ds.attrs.get("scheme")), "resolution": int(ds.attrs.get("resolution")),
             "hdx": float(ds.attrs.get("hdx")), "kernel": ds.attrs.get("kernel"), "run_time_s": ds.attrs.get("run_time_s"),
             "n_steps": ds.attrs.get("n_steps"), "dt": ds.attrs.get("dt"), **config.get("case_params", {}),
             "converted_from": f"snapshots of the sphverify run dataset {path}"}
    return ParticleRun(times=np.asarray(ds["snapshot_time"].values, float), fields=fields,
                       attrs={k: v for k, v in attrs.items() if v is not None}, source=str(path))
