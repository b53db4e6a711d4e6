"""Which existing files sphverify may replace: the ones it wrote, by provenance, never by content.

A file is sphverify's when its own metadata says so, in a field a file made by anything else
does not carry by accident:

- netCDF (``.nc``): the global attribute ``written_by = "sphverify"`` (``io.write_dataset``
  stamps it on every dataset);
- PNG: a ``written_by = sphverify`` text chunk (``io.atomic_savefig`` passes it to matplotlib
  as ``metadata``); a PNG matplotlib made for someone else has only ``Software: Matplotlib``;
- PDF: an Info ``/Creator`` starting with ``sphverify`` (the report sets it);
- HTML: a ``<meta name="generator" content="sphverify ...">`` *and* a sidecar record whose
  content hash is the file's (an HTML page that merely mentions sphverify is not one);
- anything else (the claims table ``.md``, ``convergence.csv``): a sidecar record
  ``.NAME.sphverify.json`` beside the file with the SHA-256 of its content. A file edited by
  hand after sphverify wrote it no longer matches its record, so it is the user's now.

Anything that is not sphverify's is replaced only with ``--overwrite`` (``check_replace``).
"""
from __future__ import annotations

import hashlib
import json
import os
import struct
from pathlib import Path

from sphverify.atomic import OutputError, write_atomically

MARK_KEY = "written_by"
MARK_VALUE = "sphverify"
SIDECAR_SUFFIX = ".sphverify.json"
GENERATOR_META = f'<meta name="generator" content="{MARK_VALUE}'
# the longest name a write derives from an output's name: the temporary file of io.atomic_path
# (".NAME.<pid>.<8 random>.tmp", pid < 2**22 on Linux: 7 digits) and the sidecar record
# (".NAME.sphverify.json"); both must fit the folder's name limit, not only NAME
DERIVED_NAME_EXTRA = max(len("." + "." + "1234567" + "." + "abcdefgh" + ".tmp"), len("." + SIDECAR_SUFFIX))
SIDECAR_KINDS = ("html",)  # metadata field plus sidecar record; other non-nc/png/pdf files: sidecar only


def sidecar_path(path) -> Path:
    """The sidecar record of ``path``: ``.NAME.sphverify.json`` in the same folder."""
    path = Path(path)
    return path.with_name(f".{path.name}{SIDECAR_SUFFIX}")


def content_hash(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def uses_sidecar(path) -> bool:
    """Whether sphverify's ownership of ``path`` is recorded in a sidecar (not only metadata)."""
    return Path(path).suffix.lower() not in (".nc", ".png", ".pdf")


def record(path) -> Path | None:
    """After writing ``path``: its sidecar record (written atomically) for the kinds that need
    one; returns the sidecar's path (None for kinds marked in their own metadata)."""
    if not uses_sidecar(path):
        return None
    import datetime

    import sphverify

    side = sidecar_path(path)
    data = {MARK_KEY: MARK_VALUE, "file": Path(path).name, "sha256": content_hash(path),
            "size": Path(path).stat().st_size, "sphverify_version": sphverify.__version__,
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    write_atomically(side, json.dumps(data, sort_keys=True) + "\n")
    return side


def figure_metadata(fmt: str) -> dict:
    """``savefig(metadata=...)`` marking a figure as sphverify's (PNG text chunk, PDF Creator)."""
    import sphverify

    fmt = fmt.lower().lstrip(".")
    if fmt == "png":
        return {MARK_KEY: MARK_VALUE, "Software": f"sphverify {sphverify.__version__} (matplotlib)"}
    if fmt == "pdf":
        return {"Creator": f"sphverify {sphverify.__version__}"}
    return {}


def _png_text_chunks(path) -> dict:
    """The tEXt chunks of a PNG file (keyword -> text); {} if it is not a PNG."""
    out = {}
    with open(path, "rb") as f:
        if f.read(8) != b"\x89PNG\r\n\x1a\n":
            return out
        while True:
            head = f.read(8)
            if len(head) < 8:
                return out
            length, kind = struct.unpack(">I4s", head)
            if kind == b"IDAT" or kind == b"IEND" or length > 1 << 24:
                return out  # matplotlib writes its text chunks before the image data
            body = f.read(length)
            f.read(4)  # CRC
            if kind == b"tEXt" and b"\0" in body:
                key, text = body.split(b"\0", 1)
                out[key.decode("latin-1")] = text.decode("latin-1")


def _pdf_creator_is_ours(path) -> bool:
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if f.read(5) != b"%PDF-":
            return False
        # matplotlib writes the Info dictionary uncompressed near the end of the file
        f.seek(max(0, size - (1 << 16)))
        tail = f.read()
    return f"/Creator ({MARK_VALUE}".encode() in tail


def _sidecar_matches(path) -> bool:
    side = sidecar_path(path)
    try:
        data = json.loads(side.read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(data, dict) and data.get(MARK_KEY) == MARK_VALUE and data.get("file") == Path(path).name
            and data.get("sha256") == content_hash(path))


def is_ours(path) -> bool:
    """Whether the existing file ``path`` was written by sphverify and not changed since (module
    docstring); an unreadable file is not."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".nc":
            import netCDF4

            with netCDF4.Dataset(path) as d:
                return MARK_KEY in d.ncattrs() and str(d.getncattr(MARK_KEY)) == MARK_VALUE
        if suffix == ".png":
            return _png_text_chunks(path).get(MARK_KEY) == MARK_VALUE
        if suffix == ".pdf":
            return _pdf_creator_is_ours(path)
        if suffix == ".html":
            with open(path, "rb") as f:
                head = f.read(1 << 14)
            return GENERATOR_META.encode() in head and _sidecar_matches(path)
        return _sidecar_matches(path)
    except Exception:  # unreadable, truncated, not of its kind: not ours
        return False


def check_replace(path, option: str, *, overwrite: bool, dataset: bool) -> None:
    """Refuse (``io.OutputError``, one line naming ``option``) to replace an existing ``path``
    unless it is sphverify's and either a regenerated artefact (``dataset`` False: figures,
    tables, the report) or ``overwrite`` is given; a file sphverify did not write is replaced
    only with ``overwrite``. A missing path passes."""

    path = Path(path)
    text = os.fspath(path)
    if not (path.exists() or path.is_symlink()):
        return
    if not path.is_file():
        raise OutputError(f"{option}: {text!r} exists and is not a regular file")
    if overwrite:
        return
    if not is_ours(path):
        how = ("no sphverify record matches its content" if uses_sidecar(path)
               else "it carries no sphverify mark in its metadata")
        raise OutputError(f"{option}: {text!r} exists and was not written by sphverify ({how}); "
                          "refusing to replace it: pass --overwrite, or choose another path")
    if dataset:
        raise OutputError(f"{option}: {text!r} exists; pass --overwrite to replace it")


def check_name_length(path, option: str) -> None:
    """The output's name, and the temporary and sidecar names derived from it, fit the folder's
    file-name limit (a 245-character name is fine, its temporary file is not)."""

    path = Path(path)
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    try:
        path_max = os.pathconf(folder, "PC_PATH_MAX")
    except (OSError, ValueError):
        path_max = 4096
    for part in path.parent.parts:
        if len(os.fsencode(part)) > name_max:
            raise OutputError(f"{option}: folder name {part[:40]!r}... is longer than {name_max} bytes")
    n = len(os.fsencode(path.name))
    if n + DERIVED_NAME_EXTRA > name_max:
        raise OutputError(f"{option}: the file name is {n} bytes; at most {name_max - DERIVED_NAME_EXTRA} "
                          f"(the folder's limit {name_max} less {DERIVED_NAME_EXTRA} for the temporary file)")
    full = len(os.fsencode(os.path.abspath(path)))
    if full + DERIVED_NAME_EXTRA > path_max:
        raise OutputError(f"{option}: the path is {full} bytes; at most {path_max - DERIVED_NAME_EXTRA}")
