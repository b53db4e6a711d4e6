"""Integrity of the datasets sphverify reads back: a hand edit, a truncated copy or a stale
combination is refused in one line naming the file, never used.

- Every dataset ``io.write_dataset`` writes records ``data_sha256``, a hash of its variables'
  names, dimensions and values (``data_hash``; attributes are not covered, they hold the hash
  and the provenance). ``io.read_dataset`` recomputes it: an edit of any value (e.g.
  ``final_velocity_error_l1`` 0.0202 -> 0.01 in ``combined.nc``) no longer matches.
- A study's ``combined.nc`` also records ``run_file_sha256``, the SHA-256 of each run file it
  was built from (``sweep.combine.combine_study``). ``read_combined`` refuses it when one of
  those files changed or vanished, or when ``runs/`` holds a run file newer than the
  combination that it was not built from (stale: the sweep was interrupted before combining).
- ``read_consistency`` refuses a consistency dataset without the study's variables (a
  truncated or foreign file would otherwise give a report of "0 claims").

A dataset written before these records existed has none; it is read as before (the stale
check by modification times still applies to a combined dataset).
"""
from __future__ import annotations

import json
from pathlib import Path


from sphverify.config import ConfigError

from sphverify.datahash import (  # noqa: F401 (the dataset hash lives below io; re-exported)
    DATA_HASH_ATTR, check_data_hash, data_hash, file_hash, stamp_data_hash)

RUN_HASHES_ATTR = "run_file_sha256"


def run_file_hashes(study_folder, run_files) -> dict:
    """``{relative run file: sha256}`` of the run files (relative to ``study_folder``) that exist."""
    out = {}
    for rel in run_files:
        p = Path(study_folder) / rel
        if rel and p.is_file():
            out[str(rel)] = file_hash(p)
    return out


def read_combined(path):
    """A study's combined dataset, checked: readable, its data as recorded (``read_dataset``),
    a study dataset at all, and built from the run files now beside it (module docstring).
    Raises ConfigError naming the file."""
    from sphverify.io import read_dataset

    path = Path(path)
    ds = read_dataset(path)
    if "study" not in ds.attrs or "status" not in ds.data_vars:
        raise ConfigError(f"{path}: not a sphverify study dataset (no study attribute or run status)")
    folder = path.parent
    recorded = ds.attrs.get(RUN_HASHES_ATTR)
    hint = "rerun `sphverify sweep` on the study to recombine"
    if recorded:
        try:
            hashes = json.loads(recorded)
        except ValueError:
            raise ConfigError(f"{path}: its {RUN_HASHES_ATTR} record is not valid JSON (edited or damaged); "
                              f"{hint}") from None
        for rel, digest in sorted(hashes.items()):
            p = folder / rel
            if not p.is_file():
                raise ConfigError(f"{path}: run file {rel} it was built from is missing; {hint}")
            if file_hash(p) != digest:
                raise ConfigError(f"{path}: run file {rel} changed after the combination was built; {hint}")
    else:
        hashes = {}
    combined_time = path.stat().st_mtime
    newer = [f.name for f in sorted((folder / "runs").glob("*.nc"))
             if f"runs/{f.name}" not in hashes and f.stat().st_mtime > combined_time]
    if newer:
        raise ConfigError(f"{path} is older than its run file(s) {', '.join(newer[:3])}"
                          f"{' ...' if len(newer) > 3 else ''} (stale); {hint}")
    return ds


def read_consistency(path):
    """The consistency study's dataset, checked (readable, data as recorded, not empty)."""
    from sphverify.io import read_dataset

    path = Path(path)
    ds = read_dataset(path)
    if not ds.data_vars or not ds.sizes:
        raise ConfigError(f"{path}: holds no consistency results (empty or truncated); rerun `sphverify consistency`")
    return ds
