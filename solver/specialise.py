"""Build specialised copies of a template module (``solver.rhs_template``).

A template has a binding block (between ``BEGIN`` and ``END``) of functions and compile-time
constants; a request names the bindings it changes, the others keep the template's defaults.
The loops below the block are written in the template's short forms (neighbour loops, slot
calls, shared loop bodies) and expanded here by ``solver.pairloop``, so every generated loop
has the one pair loop of that module, and each slot call passes what the bound function
declares.

Why generated modules rather than closures: Numba's on-disk cache cannot key a closure over
other jitted functions (it misses on every process start), but it caches functions of a real
source file that refer to jitted functions as globals. So each configuration gets its own small
file, named by a hash of its bindings and of the solver's sources, and Numba caches it
normally; a second process start loads the machine code instead of compiling.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

from solver import pairloop
from solver.registry import SLOTS

BEGIN = "# --- bindings (replaced by solver.specialise) ---"
END = "# --- end bindings ---"
_SOLVER_DIR = Path(__file__).resolve().parent
_loaded: dict[str, object] = {}
_pruned = False


def cache_dir() -> Path:
    """Where generated modules live: ``generated/`` of the toolkit's one cache folder
    (``solver.cache_guard.cache_root``: ``$SPHVERIFY_CACHE_DIR``, else ``~/.cache/sphverify``;
    Numba's cache of them is under its ``numba/``). Never inside the installed package: a wheel
    must not ship them and site-packages need not be writable."""
    from solver.cache_guard import cache_root

    d = cache_root() / "generated"
    d.mkdir(parents=True, exist_ok=True)
    return d


#: A generated module of another solver source is pruned once it has not been written for this
#: long: the cache folder is per user, shared by every checkout and installed copy, and a
#: checkout with other sources may be running now (its module must not vanish under it).
STALE_AFTER_S = 24 * 3600.0


def prune_stale(directory: Path, source_tag: str, older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove generated modules of other solver sources (``_sphv_*`` files whose source tag is
    not ``source_tag``, unmodified for ``older_than_s``) and their Numba cache files; returns
    what was removed."""
    import time

    from solver.cache_guard import numba_cache_subdir

    removed = []
    numba_dirs = [directory / "__pycache__", numba_cache_subdir(directory)]
    now = time.time()
    for f in directory.glob("_sphv_*.py"):
        parts = f.stem.split("_")
        try:
            recent = now - f.stat().st_mtime < older_than_s
        except OSError:
            continue
        if len(parts) >= 5 and parts[-2] != source_tag and not recent:
            for g in [f, *(g for d in numba_dirs for g in d.glob(f"{f.stem}.*"))]:
                try:
                    g.unlink()
                    removed.append(g)
                except OSError:  # another process pruned it first
                    pass
    return removed


_announced = False


def _announce_compilation(directory: Path, modname: str):
    """Say once per process, on stderr, that this configuration's functions are compiled now
    (no Numba index of the generated module yet): a one-time cost, 10-25 s on 2 busy cores for the
    11 functions of a Taylor-Green run (measured), paid again only when the solver changes."""
    global _announced
    from solver.cache_guard import numba_cache_subdir

    if _announced:
        return
    if any(numba_cache_subdir(directory).glob(f"{modname}.*.nbi")) or any(
            (directory / "__pycache__").glob(f"{modname}.*.nbi")):
        return
    _announced = True
    print(f"solver: compiling this configuration's functions (one time, about 10-25 s; cached in "
          f"{directory.parent})", file=sys.stderr, flush=True)


def _solver_source_hash() -> str:
    h = hashlib.sha1()
    for f in sorted(_SOLVER_DIR.glob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()


_SOURCE_HASH = _solver_source_hash()


def solver_source_hash() -> str:
    """SHA-1 of the solver's sources at import (keys the generated modules and run reuse)."""
    return _SOURCE_HASH


def _binding_line(name: str, value) -> str:
    if isinstance(value, (bool, int, float)):
        return f"{name} = {value!r}"
    py = getattr(value, "py_func", value)  # a numba dispatcher or a plain function
    return f"from {py.__module__} import {py.__name__} as {name}"


def default_lines(default_block: str) -> dict:
    """The template's binding block as ``{name: line}`` (its defaults)."""
    out = {}
    for line in default_block.splitlines():
        line = line.strip()
        if line.startswith("from ") and " as " in line:
            out[line.rsplit(" as ", 1)[1].strip()] = line
        elif "=" in line and not line.startswith("#"):
            out[line.split("=", 1)[0].strip()] = line
    return out


def _default_function(line: str):
    module, rest = line[len("from "):].split(" import ", 1)
    return getattr(importlib.import_module(module.strip()), rest.split(" as ", 1)[0].strip())


def check_bindings(template: str, default_block: str, bindings: dict):
    """Every binding must be one of the template's bound names, each a function (jitted or
    plain) or a bool/int/float constant; ValueError naming the binding otherwise. (A name left
    out keeps the template's default.)"""
    expected = set(default_lines(default_block))
    unknown = sorted(set(bindings) - expected)
    if unknown:
        raise ValueError(f"{template} binding(s) {', '.join(unknown)}: unknown; the template binds "
                         f"{', '.join(sorted(expected))}")
    for name, value in bindings.items():
        if not isinstance(value, (bool, int, float)) and not callable(getattr(value, "py_func", value)):
            raise ValueError(f"{template} binding {name}: expected a function or a constant, got {value!r}")


def specialise(template: str, bindings: dict):
    """Return the module ``template`` with its binding block replaced by ``bindings``
    (name -> jitted function or constant). Identical requests return the same module."""
    spec = importlib.util.find_spec(template)
    source = Path(spec.origin).read_text()
    head, rest = source.split(BEGIN, 1)
    defaults, tail = rest.split(END, 1)
    check_bindings(template, defaults, bindings)
    lines = default_lines(defaults)
    block = "\n".join(_binding_line(k, bindings[k]) if k in bindings else lines[k] for k in sorted(lines))
    slots = {k: bindings[k] if k in bindings else _default_function(lines[k]) for k in lines if k in SLOTS}
    tail = pairloop.expand(tail, slots)
    text = f"# generated by solver.specialise from {template}; do not edit\n{head}{BEGIN}\n{block}\n{END}{tail}"
    key = hashlib.sha1((text + _SOURCE_HASH).encode()).hexdigest()[:16]
    tag = _SOURCE_HASH[:8]  # the solver sources the module was generated from (pruning key)
    modname = f"_sphv_{template.rsplit('.', 1)[-1].replace('_', '')}_{tag}_{key}"
    if modname in _loaded:
        return _loaded[modname]
    directory = cache_dir()
    global _pruned
    if not _pruned:
        prune_stale(directory, tag)
        _pruned = True
    path = directory / f"{modname}.py"
    if not path.exists() or path.read_text() != text:
        # atomic: parallel sweep workers may generate the same file at once; 0644 like any
        # source file (mkstemp creates 0600)
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            with os.fdopen(fd, "w") as f:
                f.write(text)
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except OSError as e:  # read-only or full cache folder: no empty temporary file left behind
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)
            raise OSError(e.errno, f"cannot write the solver's generated code in {directory} ({e.strerror}); "
                          "set SPHVERIFY_CACHE_DIR to a writable folder with free space") from None
    _announce_compilation(directory, modname)
    mspec = importlib.util.spec_from_file_location(modname, path)
    module = importlib.util.module_from_spec(mspec)
    sys.modules[modname] = module
    mspec.loader.exec_module(module)
    _loaded[modname] = module
    return module
