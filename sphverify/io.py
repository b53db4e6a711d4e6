"""Dataset files: atomic writes (nothing half-written is ever visible), checked reads, and the
checks every output path gets before a command starts any work (``check_output``)."""
from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path

import xarray as xr

from sphverify.atomic import (  # noqa: F401 (the one atomic-write mechanism; re-exported)
    OutputError, _pid_alive, _tmp_prefix, atomic_path, remove_stale_temporaries_of, write_atomically)
from sphverify.config import ConfigError
from sphverify.datahash import check_data_hash, stamp_data_hash
from sphverify.ownership import check_name_length, check_replace, figure_metadata, is_ours
from sphverify.ownership import record as record_ownership

# attribute write_dataset stamps on every dataset: how check_output knows a file is sphverify's
WRITTEN_BY = "written_by"
WRITTEN_BY_VALUE = "sphverify"
# a dataset's attributes, its variables' headers and the HDF5 superblock are ~20-60 kB for the
# datasets sphverify writes (measured: a 50-output run 41 kB); the free-space check adds this
OUTPUT_MARGIN_BYTES = 1 << 20


def atomic_write(path, data, *, record: bool = False) -> Path:
    """Write ``data`` (bytes or str) to ``path`` atomically (``atomic_path``); ``record``: then
    the sidecar record that marks it as sphverify's (``sphverify.ownership.record``)."""
    write_atomically(path, data)
    if record:
        record_ownership(path)
    return Path(path)


def atomic_savefig(fig, path, **kwargs) -> Path:
    """``fig.savefig`` to ``path`` atomically; the format comes from ``path``'s suffix."""
    kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    # the provenance mark check_output recognises (sphverify.ownership)
    kwargs["metadata"] = {**figure_metadata(kwargs["format"]), **(kwargs.get("metadata") or {})}
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return Path(path)


def write_dataset(ds: xr.Dataset, path, title: str | None = None) -> Path:
    """Write ``ds`` to netCDF at ``path`` atomically: a temporary file in the same folder,
    then ``os.replace``, so an interrupted write leaves either the old file or none. A write
    that fails (full disk, read-only folder) raises ``OutputError`` naming the file. Every
    dataset gets its CF-1.10 metadata here (``sphverify.cf.conform``; ``title``)."""
    from sphverify.cf import conform  # lazy: sphverify.cf costs ~0.6 s to import (-X importtime)

    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries_of(path)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_tmp_prefix(path), suffix=".tmp")
        os.close(fd)
    except OSError as e:
        raise OutputError(f"cannot write {str(path)!r}: {e.strerror or e}") from None
    ds = conform(ds.copy(), title=title)
    ds.attrs[WRITTEN_BY] = WRITTEN_BY_VALUE
    ds.attrs.pop("data_sha256", None)  # a dataset read back: its old record is replaced below
    try:
        ds.to_netcdf(tmp)
        ds.attrs.update(stamp_data_hash(tmp))  # read_dataset refuses the file when its values change
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, (OSError, RuntimeError)) and not isinstance(e, (KeyboardInterrupt,)):
            # netCDF4 reports a full disk or a vanished folder as RuntimeError("NetCDF: HDF error")
            free = _free_bytes(path.parent)
            where = f"; {free / 1e6:.1f} MB free in {path.parent}" if free is not None else ""
            raise OutputError(f"cannot write {str(path)!r}: {type(e).__name__}: "
                              f"{str(e).strip().splitlines()[0] if str(e).strip() else ''}{where}") from None
        raise
    return path


def _free_bytes(folder) -> int | None:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def read_dataset(path) -> xr.Dataset:
    """Open a dataset fully into memory; a missing or corrupt file gets an error naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset {str(path)!r} does not exist")
    try:
        with xr.open_dataset(path) as ds:
            loaded = ds.load()
    except Exception as e:  # netCDF4/HDF5 raise a variety of types for truncated files
        first_line = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise ConfigError(f"dataset {str(path)!r} is not a readable netCDF file ({type(e).__name__}: {first_line})") from None
    from sphverify.cf import unconform
    check_data_hash(loaded, path)  # a hand edit or damage since sphverify wrote it: refused
    return unconform(loaded)  # the case-scale units the writers gave (the file has CF units)


# --------------------------------------------------------------------------------------------
# Output paths, checked before any work


def written_by_sphverify(path) -> bool:
    """Whether the existing file ``path`` is one sphverify wrote, by its provenance record
    (``sphverify.ownership.is_ours``: metadata or a sidecar with its hash), never by content."""
    return is_ours(path)


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.abspath(a) == os.path.abspath(b)


def check_output(path, option: str, suffixes=(".nc",), *, overwrite: bool = False, inputs=(),
                 estimate_bytes: int = 0, replace_own: bool = False) -> Path:
    """Refuse, with one line naming ``option``, an output path that would fail or destroy
    something: empty, the wrong kind (suffix), a directory, an input of the same command, an
    existing file sphverify did not write (``sphverify.ownership``: by its provenance record)
    or an existing dataset without ``overwrite`` (``replace_own``: regenerated artefacts such as
    figures replace their own earlier version), a name too long for its temporary file, a folder
    that cannot be written, or less free space than ``estimate_bytes``.
    Creates nothing; returns the path."""
    text = os.fspath(path) if path is not None else ""
    if not str(text).strip():
        raise OutputError(f"{option}: an empty path; give a file name")
    path = Path(text)
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputError(f"{option}: {text!r} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise OutputError(f"{option}: {text!r} is a directory; give a file name")
    for src in inputs:
        if src is not None and _same_file(path, Path(src)):
            raise OutputError(f"{option}: {text!r} is also an input of this command; choose another output")
    check_name_length(path, option)
    check_replace(path, option, overwrite=overwrite, dataset=not replace_own)
    check_writable_folder(path.parent, option, estimate_bytes)
    return path


def check_writable_folder(folder, option: str, estimate_bytes: int = 0) -> Path:
    """The nearest existing ancestor of ``folder`` must be a folder this process can create
    files in (probed with a temporary file: permission bits lie for root and read-only
    mounts) with room for ``estimate_bytes`` plus a margin."""
    folder = Path(folder) if os.fspath(folder) else Path(".")
    anc = folder
    while not anc.exists():
        if anc.parent == anc:
            raise OutputError(f"{option}: {str(folder)!r} is on no existing drive or folder")
        anc = anc.parent
    if not anc.is_dir():
        raise OutputError(f"{option}: {str(anc)!r} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=anc, prefix=".sphverify-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        reason = "read-only" if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM) else (e.strerror or str(e))
        raise OutputError(f"{option}: cannot write in {str(anc)!r} ({reason})") from None
    free = _free_bytes(anc)
    need = int(estimate_bytes) + OUTPUT_MARGIN_BYTES
    if free is not None and free < need:
        raise OutputError(f"{option}: {free / 1e6:.1f} MB free in {str(anc)!r}, the output needs about "
                          f"{need / 1e6:.1f} MB")
    return anc
