"""CF-1.10 metadata of every dataset sphverify writes (``conform``, called by
``sphverify.io.write_dataset``): the global ``Conventions``, ``title``, ``history``, ``source``
and the provenance (version, git commit); per variable a ``long_name`` and a UDUNITS ``units``;
a coordinate variable for every dimension.

Units. The solver's quantities are non-dimensional: a time is t / (L/U), an energy is E /
(rho0 L^2 U^2) per unit depth. UDUNITS knows no "L/U" (it would even read "L" as litre), so
such a variable gets ``units = "1"`` and the case scales it is measured in as
``units_scale = "L/U"`` (and in its ``long_name``, "time [L/U]"): a netCDF tool reads a number
of the right dimension (one), a person reads the scale. Physical units (wall-clock seconds)
stay UDUNITS strings ("s").
"""
from __future__ import annotations

import datetime
import re
import sys

import numpy as np
import xarray as xr

from sphverify.units import simplify_units

CONVENTIONS = "CF-1.10"
SCALE_ATTR = "units_scale"
# the physical units sphverify writes, as UDUNITS spells them; any other unit string is an
# expression of the case's scales (non-dimensional, units "1")
PHYSICAL_UNITS = frozenset({"1", "s", "ns", "s-1", "byte", "percent"})
_PHYSICAL_ALIASES = {"seconds": "s", "second": "s", "1/s": "s-1", "per second": "s-1", "bytes": "byte", "%": "percent",
                     "": "1", "dimensionless": "1", "none": "1"}


def cf_units(text) -> tuple[str, str | None]:
    """``(units, scale)`` of a unit string as sphverify writes it: a physical unit is returned as
    its UDUNITS spelling with no scale; an expression of case scales ("L (U/L)") is
    dimensionless, ``("1", "U")`` with the simplified scale."""
    raw = str(text).strip()
    if raw.lower() in _PHYSICAL_ALIASES:
        return _PHYSICAL_ALIASES[raw.lower()], None
    if raw in PHYSICAL_UNITS:
        return raw, None
    scale = simplify_units(raw)
    return ("1", None) if scale == "1" else ("1", scale)


# units of a number whose writer declared none, by its name (benchmark and study datasets):
# wall-clock times end in "_s" (or carry "_s_"), costs per pair in nanoseconds; counts,
# ratios, shares, flags, CFL numbers and errors relative to a scale are dimensionless. A number
# matching none keeps no units, and the CF test names it.
_SECONDS = re.compile(r"(^|_)s($|_)|seconds")
_NANOSECONDS = re.compile(r"(^|_)ns(_|$)")
_DIMENSIONLESS = re.compile(r"cfl|ratio|share|error|(^|_)n_|particles|count|speedup|threads|pairs|flag|probe|order|hdx|"
                            r"resolution|load|cores|steps|interactions|evaluations|fluid|rebuilds|stable|"
                            r"applicable|bound|front|diff|level|eps|^h$|^h_|build|fraction|index|repeats|per_step|nx|warm|"
                            r"extrapolated|cheapest")


def default_units(name: str) -> str | None:
    """The unit of an undeclared numeric variable from its name (``None``: no rule applies)."""
    if _NANOSECONDS.search(name):
        return "ns"
    if _SECONDS.search(name):
        return "s"
    if _DIMENSIONLESS.search(name):
        return "1"
    return None


def _index_coordinate(ds: xr.Dataset, dim: str) -> xr.Dataset:
    ds = ds.assign_coords({dim: (dim, np.arange(ds.sizes[dim], dtype=np.int32))})
    ds[dim].attrs.update(long_name=f"index along {dim.replace('_', ' ')}", units="1")
    return ds


def _label(var: xr.DataArray, name: str) -> None:
    attrs = var.attrs
    if not attrs.get("long_name"):
        attrs["long_name"] = str(attrs.get("description") or name.replace("_", " "))
    if "units" not in attrs:
        if var.dtype.kind in "OUSb":
            attrs["units"] = "1"  # strings and flags: dimensionless
        elif default_units(name) is not None:
            attrs["units"] = default_units(name)
        return  # a number without units: ``missing_units`` reports it
    units, scale = cf_units(attrs["units"])
    attrs["units"] = units
    attrs.pop(SCALE_ATTR, None)
    if scale:
        attrs[SCALE_ATTR] = scale
        attrs["long_name"] = f"{attrs['long_name']} [{scale}]"


def unconform(ds: xr.Dataset) -> xr.Dataset:
    """The inverse of ``conform``'s unit split, for a dataset read back: ``units`` is the scale
    expression again and the long name without it, as the writers made them (so that a dataset
    read and written again is labelled once)."""
    for name in ds.variables:
        attrs = ds[name].attrs
        scale = attrs.pop(SCALE_ATTR, None)
        if scale:
            attrs["units"] = scale
            suffix = f" [{scale}]"
            if str(attrs.get("long_name", "")).endswith(suffix):
                attrs["long_name"] = attrs["long_name"][: -len(suffix)]
    return ds


def missing_units(ds: xr.Dataset) -> list[str]:
    """Variables (data and coordinates) without a ``units`` attribute."""
    return [str(n) for n in ds.variables if "units" not in ds[n].attrs]


def _command_line() -> str:
    argv = [a for a in sys.argv if a]
    prog = argv[0].rsplit("/", 1)[-1] if argv else "python"
    return " ".join([prog] + argv[1:])


def conform(ds: xr.Dataset, title: str | None = None) -> xr.Dataset:
    """``ds`` with CF-1.10 metadata (in place where xarray allows; returns the dataset):
    global ``Conventions``, ``title`` (``title`` or the dataset's own, else a generic one),
    ``source``, ``history`` (one line per write, appended), sphverify's provenance when the
    writer gave none; per variable ``long_name`` and UDUNITS ``units`` (``cf_units``), and an
    index coordinate for every dimension that has no coordinate variable."""
    from sphverify.provenance import provenance

    for dim in list(ds.dims):
        if dim not in ds.variables:
            ds = _index_coordinate(ds, dim)
    for name in ds.variables:
        _label(ds[name], str(name))
    attrs = ds.attrs
    if "sphverify_version" not in attrs or "git_commit" not in attrs:
        prov = provenance()
        for k, v in prov.items():
            attrs.setdefault(k, v)
    attrs["Conventions"] = CONVENTIONS
    if title:
        attrs["title"] = title
    elif not attrs.get("title"):
        case = attrs.get("case")
        attrs["title"] = f"sphverify results: case {case}" if case else "sphverify results"
    attrs["source"] = (f"sphverify {attrs['sphverify_version']} (git {attrs['git_commit']}): weakly-compressible "
                       "SPH solver and verification harness")
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    line = f"{now}: written by sphverify {attrs['sphverify_version']} ({_command_line()})"
    previous = str(attrs.get("history", "")).strip()
    attrs["history"] = f"{previous}\n{line}" if previous else line
    return ds
