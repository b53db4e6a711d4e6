"""The hash of a dataset's data (``data_sha256``), stamped by ``io.write_dataset`` and checked by
``io.read_dataset``, and the SHA-256 of a file: below ``io`` (which uses them) and
``integrity`` (which checks studies with them; see its docstring)."""
from __future__ import annotations

import hashlib

import numpy as np

from sphverify.config import ConfigError

DATA_HASH_ATTR = "data_sha256"


def _value_bytes(values) -> bytes:
    """Values in a form that survives the netCDF round trip unchanged: integers and booleans
    as int64, floats as float64 with one NaN pattern, strings joined, times as integers."""
    a = np.asarray(values)
    kind = a.dtype.kind
    if kind in "biu":
        return np.ascontiguousarray(a, dtype=np.int64).tobytes()
    if kind == "f":
        f = np.array(a, dtype=np.float64)
        f[np.isnan(f)] = np.nan  # one NaN bit pattern, whatever the writer or reader made
        return f.tobytes()
    if kind in "Mm":
        return np.ascontiguousarray(a.astype("int64")).tobytes()
    return "\x1f".join(v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)
                       for v in a.ravel()).encode("utf-8")


def data_hash(ds) -> str:
    """SHA-256 of a dataset's variables (data and coordinates): name, dims, shape, values."""
    h = hashlib.sha256()
    for name in sorted(map(str, ds.variables)):
        var = ds.variables[name]
        h.update(f"{name}|{','.join(map(str, var.dims))}|{var.shape}|".encode())
        h.update(_value_bytes(var.values))
    return h.hexdigest()


def stamp_data_hash(path) -> dict:
    """Record ``data_hash`` in the netCDF file ``path`` as its readers will decode it (read
    back, so that an encoding that changes values cannot make a fresh file look edited);
    returns the attribute."""
    import netCDF4
    import xarray as xr

    with xr.open_dataset(path) as back:
        digest = data_hash(back.load())
    with netCDF4.Dataset(path, "a") as nc:
        nc.setncattr(DATA_HASH_ATTR, digest)
    return {DATA_HASH_ATTR: digest}


def file_hash(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def check_data_hash(ds, path) -> None:
    """Refuse ``ds`` (read from ``path``) when its values no longer match its recorded hash."""
    recorded = ds.attrs.get(DATA_HASH_ATTR)
    if recorded is None:
        return
    if str(recorded) != data_hash(ds):
        raise ConfigError(f"dataset {str(path)!r}: its data no longer match the hash sphverify recorded when it "
                          "wrote it (edited or damaged); rerun the command that made it")
