"""Atomic file writes (nothing half-written is ever visible) and the error of an output path
that cannot be written: the lowest file layer, used by ``io`` and ``ownership``."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from sphverify.config import ConfigError


class OutputError(ConfigError):
    """An output path that cannot or must not be written (named, with the reason)."""


def _tmp_prefix(path: Path) -> str:
    # the writer's pid is in the name, so a later write can tell a dead writer's leftovers
    # (SIGKILL mid-write) from a live concurrent writer's temporary file
    return f".{path.name}.{os.getpid()}."


def remove_stale_temporaries_of(path) -> list[Path]:
    """Temporary files of interrupted writes of ``path`` (``.NAME.<pid>.*.tmp``) whose writer
    process no longer exists; returns what was removed."""
    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        parts = tmp.name[len(path.name) + 2:].split(".")
        pid = int(parts[0]) if parts and parts[0].isdigit() else None
        if pid is not None and pid != os.getpid() and _pid_alive(pid):
            continue
        if pid == os.getpid():
            continue
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def atomic_path(path, mode: int = 0o644):
    """The one atomic-write mechanism: yields a temporary path in the target's folder; on
    success it gets ``mode`` and replaces ``path`` (``os.replace``), on any error or interrupt it
    is removed, so readers see the old file or the new one, never half of it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries_of(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_tmp_prefix(path), suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, mode)  # mkstemp makes 0600; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_atomically(path, data) -> Path:
    """Write ``data`` (bytes or str) to ``path`` atomically (``atomic_path``)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
    return Path(path)
