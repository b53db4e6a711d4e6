"""What a single command does first, before the heavy imports (kept free of them)."""
from __future__ import annotations


def skip_dask_in_this_process() -> bool:
    """Hide dask from this process when nothing has imported dask or xarray yet; returns
    whether it did. xarray imports dask and dask.array at the first Dataset it builds (to test
    ``isinstance`` against dask arrays) and dask.distributed when it writes netCDF: about 250
    modules, 0.5-0.6 s of every ``sphverify run`` where dask is installed (the test extra
    installs it). A single run holds numpy arrays only. xarray decides once, at its import,
    whether dask is available (``importlib.util.find_spec``, which returns None for a module
    set to None in ``sys.modules``), so this must come before xarray is imported."""
    import sys

    if "dask" in sys.modules or "xarray" in sys.modules:
        return False
    sys.modules["dask"] = None
    return True
