"""The run command's options as a parser, and what every command needs before work starts
(the cache folder checked, a case's own output kept off stdout). A lower layer than the
commands: ``sphverify.cli``, the sweep and the benchmarks share these."""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path

from sphverify.cases import builtin_cases
from sphverify.config import RUN_OPTIONS, Option


def add_option(parser: argparse.ArgumentParser, o: Option):
    flag = "--" + o.name.replace("_", "-")
    # an option whose default is None says its default in its own help text (t_end, cfl, threads)
    help_text = (f"{o.help} ({o.describe_range()})" if o.default is None
                 else f"{o.help} (default: {o.default}; {o.describe_range()})")
    # parse as strings: RunConfig validates types and ranges with one message format
    parser.add_argument(flag, dest=o.name, default=None, metavar=o.type.__name__.upper(), help=help_text)


RUN_FLAGS = ("case", "out", "quiet", "checkpoint", "resume", "overwrite", "allow_large")


def run_parser(case=None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sphverify run", allow_abbrev=False,
                                description="Run one case and write an xarray dataset (netCDF).")
    p.add_argument("case", help=f"a built-in case ({', '.join(builtin_cases())}) or a Python file defining CASE")
    p.add_argument("--out", required=True, help="output netCDF file, .nc (written atomically)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    p.add_argument("--allow-large", action="store_true",
                   help="run past the cost limits (particles, memory, steps, hours; see README)")
    p.add_argument("--checkpoint", default=None, metavar="PATH.npz",
                   help="save the state at every output (bitwise restart); refused if PATH exists without --resume")
    p.add_argument("--resume", action="store_true",
                   help="continue from --checkpoint PATH (made by the same configuration) bit for bit")
    for o in RUN_OPTIONS:
        add_option(p, o)
    if case is not None and case.parameters:
        g = p.add_argument_group(f"parameters of case {case.name}")
        for o in case.parameters:
            add_option(g, o)
    return p


def dataset_size_estimate(config, cost) -> int:
    """Bytes of a run dataset: ~40 time series of n_outputs + 1 doubles, 7 fields per
    particle per snapshot (measured: a 50-output run is 41 kB, mostly headers)."""
    return 64_000 + (config.n_outputs + 1) * 40 * 8 + config.snapshots * cost.particles * 7 * 8


# the generated solver modules and Numba's compiled code of one configuration: ~0.3-2 MB
CACHE_NEEDS_BYTES = 16 << 20


def check_cache_folder() -> Path:
    """The solver's cache folder (``SPHVERIFY_CACHE_DIR`` or the per-user cache) exists or can
    be made, can be written and has room, checked before any run (one line naming it)."""
    # lazy: sphverify.io imports xarray (~0.25 s measured with -X importtime), which the run
    # command keeps off its start-up until the options are checked (sphverify.startup)
    from sphverify.io import OutputError, check_writable_folder

    env = os.environ.get("SPHVERIFY_CACHE_DIR")
    if env is not None and not env.strip():
        raise OutputError("SPHVERIFY_CACHE_DIR: an empty path; unset it or give a writable folder")
    base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "sphverify"
    try:
        return check_writable_folder(base, "SPHVERIFY_CACHE_DIR (the solver's cache folder)", CACHE_NEEDS_BYTES)
    except OutputError as e:
        raise OutputError(f"{e}; set SPHVERIFY_CACHE_DIR to a writable folder with free space") from None


def user_code(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` with ``sys.stdout`` sent to stderr: a case's own ``print``
    (loading, setup, metrics) never mixes into the JSON line a command prints on stdout."""
    with contextlib.redirect_stdout(sys.stderr):
        try:
            return fn(*args, **kwargs)
        finally:
            sys.stderr.flush()
