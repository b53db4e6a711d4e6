"""One cache folder, and a corrupt Numba cache file is a cache miss, not an error.

``cache_root()`` is the one folder of everything the toolkit caches: the generated solver
modules (``generated/``), Numba's compiled code of every solver function (``numba/``, by a
cache locator for the solver's source folders only, unless ``NUMBA_CACHE_DIR`` is set) and the reference
solutions (``references/``). It is ``$SPHVERIFY_CACHE_DIR`` when set, else the per-user
``$XDG_CACHE_HOME/sphverify`` (``~/.cache/sphverify``), the same for ``make`` and for the
command typed by hand.

Numba unpickles its on-disk cache (``*.nbi`` index, ``*.nbc`` data) without a guard: a file
truncated by a kill or a full disk raises at every later load of that function, in every
process, until someone deletes it by hand. ``install()`` wraps the cache's load so that any
failure removes that function's index and data files, says so once on stderr, and compiles
afresh (the compiled code is the same; only the cache is rebuilt).
"""
from __future__ import annotations

import glob
import os
import sys
from pathlib import Path

_INSTALLED = False


def cache_root() -> Path:
    """The toolkit's cache folder (see the module docstring); not created here."""
    env = os.environ.get("SPHVERIFY_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sphverify"


def numba_cache_dir() -> Path:
    """Where Numba keeps the compiled solver code: ``$NUMBA_CACHE_DIR`` when the user set it,
    else ``cache_root() / "numba"``."""
    return Path(os.environ["NUMBA_CACHE_DIR"]) if os.environ.get("NUMBA_CACHE_DIR") else cache_root() / "numba"


def numba_cache_subdir(source_dir) -> Path:
    """Numba's cache folder for the functions of the source files in ``source_dir`` (its
    ``UserProvidedCacheLocator`` naming: the folder's name and a SHA-1 of its absolute path)."""
    import hashlib

    path = os.path.abspath(source_dir)
    return numba_cache_dir() / f"{os.path.basename(path)}_{hashlib.sha1(path.encode()).hexdigest()}"


def _remove_entry(cache) -> list[str]:
    impl_file = getattr(cache, "_cache_file", None)
    index = getattr(impl_file, "_index_path", None)
    removed = []
    if index:
        base = index[: -len(".nbi")] if index.endswith(".nbi") else index
        for path in [index, *glob.glob(glob.escape(base) + ".*.nbc")]:
            try:
                os.unlink(path)
                removed.append(path)
            except OSError:
                pass
    return removed


_SOLVER_DIR = os.path.dirname(os.path.abspath(__file__))


def _install_solver_locator(caching):
    """Put the cache of the solver's own functions (``solver/*.py`` and the generated modules
    in ``cache_root() / "generated"``) under ``numba_cache_dir()``: a Numba cache locator tried
    before Numba's own, for those source folders only (other code keeps Numba's default), and
    not at all when the user set ``NUMBA_CACHE_DIR``."""

    class SolverCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(numba_cache_subdir(os.path.dirname(os.path.abspath(py_file))))

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            if os.environ.get("NUMBA_CACHE_DIR"):
                return None
            folder = os.path.dirname(os.path.abspath(py_file))
            if folder not in (_SOLVER_DIR, os.path.abspath(cache_root() / "generated")):
                return None
            return super().from_function(py_func, py_file)

    locators = caching.CacheImpl._locator_classes
    if not any(getattr(k, "__name__", "") == "SolverCacheLocator" for k in locators):
        locators.insert(0, SolverCacheLocator)


def install():
    """Make every Numba cache load robust to corrupt files (idempotent)."""
    global _INSTALLED
    if _INSTALLED:
        return
    from numba.core import caching

    _install_solver_locator(caching)
    original = caching.Cache.load_overload

    def load_overload(self, sig, target_context):
        try:
            return original(self, sig, target_context)
        except Exception as e:  # noqa: BLE001 - any failure to load a cache entry is a miss
            removed = _remove_entry(self)
            print(f"solver: removed a corrupt Numba cache entry ({type(e).__name__}: "
                  f"{str(e).strip().splitlines()[0] if str(e).strip() else ''}): {', '.join(removed) or '?'}; "
                  "recompiling", file=sys.stderr)
            return None

    caching.Cache.load_overload = load_overload
    _INSTALLED = True
