"""Provenance of a dataset: versions, git commit, host, threads, time, and the code key.

The *code key* of a run is a hash of everything that shapes its numbers besides its resolved
configuration: the solver's sources, the harness sources that turn a configuration into
particles, references and metrics (``RESULT_SHAPING``), the reference tables they read, and,
for a user case, the case file. A sweep reuses a finished run only when both its configuration
and its code key are unchanged.
"""
from __future__ import annotations

import datetime
import functools
import hashlib
import json
import platform
import subprocess
from pathlib import Path

import numba
import numpy
import scipy
import xarray

import sphverify

_REPO = Path(__file__).resolve().parent.parent
_PACKAGE = Path(__file__).resolve().parent
# sphverify sources whose edits can change a run's numbers (not the analysis or report code)
RESULT_SHAPING = ("runner.py", "config.py", "cases/*.py", "references/*.py")


def _hash_files(files) -> str:
    h = hashlib.sha1()
    for f in sorted(files):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=None)
def solver_hash() -> str:
    """Hash of the solver's sources (the one the generated right-hand sides are keyed by)."""
    from solver.specialise import solver_source_hash

    return solver_source_hash()[:16]


@functools.lru_cache(maxsize=None)
def harness_hash() -> str:
    """Hash of the result-shaping sphverify sources and the reference tables they read."""
    from sphverify.references import reference_data_dir

    files = [f for pattern in RESULT_SHAPING for f in _PACKAGE.glob(pattern)]
    ref = reference_data_dir()
    if ref is not None:
        files += [f for f in ref.iterdir() if f.suffix in (".csv", ".nc")]
    return _hash_files(files)


def local_imports(path: Path) -> list[Path]:
    """The Python files of the case file's own folder (tree) that it imports, directly or
    through each other (``import helper``, ``from helper import f``, ``from pkg import mod``):
    a change in one of them changes the case's numbers as much as a change in the case file."""
    import ast

    root = path.resolve().parent
    seen, todo = [], [path.resolve()]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.append(f)
        try:
            tree = ast.parse(f.read_text(), filename=str(f))
        except (OSError, SyntaxError, ValueError):
            continue
        names = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = f.parent if node.level else root
                for _ in range(max(0, node.level - 1)):
                    base = base.parent
                mod = (node.module or "").split(".") if node.module else []
                names += [(base, mod + [a.name]) for a in node.names] + [(base, mod)]
                continue
        for name in names:
            base, parts = (root, name.split(".")) if isinstance(name, str) else name
            for k in range(len(parts), 0, -1):  # the longest prefix that is a file of the folder
                stem = base.joinpath(*parts[:k])
                for cand in (stem.with_suffix(".py"), stem / "__init__.py"):
                    if cand.is_file() and root in cand.resolve().parents:
                        todo.append(cand.resolve())
    return seen


def case_file_hash(case_spec: str) -> str:
    """Hash of a user case file and the local modules it imports (``local_imports``);
    "builtin" for a built-in case (the harness hash covers it)."""
    path = Path(case_spec)
    if case_spec.endswith(".py") and path.is_file():
        h = hashlib.sha1()
        files = local_imports(path)
        for f in files[:1] + sorted(files[1:]):  # the case file, then its modules by path
            h.update(str(f.relative_to(path.resolve().parent)).encode())
            h.update(f.read_bytes())
        return h.hexdigest()[:16]
    return "builtin"


def code_key(case_spec: str) -> dict:
    """The code fingerprint of a run of ``case_spec``: solver, harness and case-file hashes and
    their combination ``code_key``."""
    parts = {"solver_hash": solver_hash(), "harness_hash": harness_hash(), "case_hash": case_file_hash(case_spec)}
    parts["code_key"] = hashlib.sha1("/".join(parts.values()).encode()).hexdigest()[:16]
    return parts


def _installed_commit() -> str:
    """For an installed (not editable) sphverify: the commit pip recorded for a VCS install,
    else where it was installed from (the code key identifies the sources exactly)."""
    try:
        from importlib.metadata import distribution

        info = json.loads(distribution("sphverify").read_text("direct_url.json") or "{}")
    except Exception:  # no metadata (run from a source tree without install)
        return "unknown"
    commit = info.get("vcs_info", {}).get("commit_id")
    if commit:
        return commit
    return f"unknown (installed from {info.get('url', '?')}, not a git checkout; see code_key)"


def git_commit() -> str:
    """HEAD of the checkout sphverify runs from, with ``-dirty`` if it has local changes; for
    an installed copy, what pip recorded."""
    if not (_REPO / ".git").exists() or not (_REPO / "sphverify").samefile(_PACKAGE):
        return _installed_commit()
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_REPO, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=_REPO,
                               capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance(threads: int | None = None) -> dict:
    return {
        "sphverify_version": sphverify.__version__,
        "git_commit": git_commit(),
        "python_version": platform.python_version(),
        "numpy_version": numpy.__version__,
        "numba_version": numba.__version__,
        "scipy_version": scipy.__version__,
        "xarray_version": xarray.__version__,
        "host": platform.node(),
        "platform": platform.platform(),
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "threads": int(threads if threads is not None else numba.get_num_threads()),
    }
