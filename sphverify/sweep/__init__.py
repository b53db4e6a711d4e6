"""Parameter sweeps ("studies"): a TOML file names a case, fixed options and axes to sweep;
``sphverify sweep studies/NAME.toml`` runs every point, one netCDF file per run, then combines
them into one dataset with a dimension per swept axis.

Study file (every key except ``case`` and one of ``[sweep]`` / ``[[combination]]`` is optional)::

    case = "taylor-green"            # a built-in case or a .py file (relative to the study file)
    name = "taylor_green_quick"      # default: the file's stem
    description = "..."
    output = "reports/studies/NAME"  # default reports/studies/<name>, relative to the working dir
    [fixed]                          # options shared by every run (CLI names with underscores)
    scheme = "5"
    [sweep]                          # the Cartesian product of these lists ...
    resolution = [16, 32, 64]
    hdx = [1.5, 2.0]
    [[combination]]                  # ... plus listed points (each sets exactly the swept axes;
    resolution = 128                 #     without [sweep], the combinations alone define them)
    hdx = 2.0
    [convergence]                    # analysed after the sweep (sphverify.convergence)
    metric = "velocity_error_l1"
    against = "resolution"           # a swept axis; the fit is against 1/resolution
    fit_range = [32, 128]            # optional, inclusive, in units of `against`
    order_tolerance = 0.2            # optional, see convergence.observed_order
    floor_fraction = 0.5
    expected_order = 2.0

Layout of the output folder: ``runs/<case>__<axis>-<value>__....nc`` (swept axes only, sorted
by name, values formatted by ``format_value``), ``combined.nc`` and, with ``[convergence]``,
``convergence.csv``.

Combined dataset: one dimension per swept axis (coordinates: the sorted distinct values) plus
``time``. Time series are interpolated onto a common *normalised* time grid
``time = t / t_end = k / K``, ``k = 0..K``, ``K`` the largest ``n_outputs`` of the study, so
that runs with different ``t_end`` or ``n_outputs`` share one axis; where every run has the
same output times (the usual case) the interpolation is exact. An unstable run is NaN after its
last output. When all runs share one ``t_end``, ``time`` is the physical time (the case's unit) and
``time_normalised`` the normalised one; otherwise ``time`` is normalised. Per run: ``final_<var>`` (last recorded value of each series, not interpolated), the
case's scalar summaries, ``energy_residual_max`` (max |energy_balance_residual|),
``wall_time_s`` (the whole run, including Numba's compilation or cache load in the first run
of a process), ``run_time_s`` (the time loop only), ``n_particles``, ``n_steps``, ``t_end``, and the strings ``status`` ("ok",
"unstable", "error", or "missing" for a run of the study with no file), ``error`` (the error
message, or the failure diagnosis of an unstable run), ``config`` (resolved configuration JSON)
and ``run_file``. Grid cells that are no point of the study (listed combinations) have status
"not_in_study" and NaN values.

Nothing is lost: each run file is written atomically by the sweep process as soon as the run
returns (also for failed runs, with status "error" and the message); a re-run skips runs whose
file reads back with status "ok" and the same configuration (threads aside), and reruns the
others. A lock file keeps two sweeps out of one output folder.

Parallelism: ``--jobs N`` local processes (spawn), each run with
``min(threads_for(n_particles), cores // N)`` Numba threads (``solver.threads``: one thread
below 1000 particles, never more than the cores other processes leave free) unless the study
fixes ``threads``; ``--jobs 1`` runs in the sweep process itself. With
``--scheduler ADDRESS`` runs go to a Dask distributed cluster (workers need sphverify
importable); each run then uses 1 thread unless the study fixes ``threads``. Results do not
depend on the executor: a run is deterministic for a given configuration.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package
    import tomli as tomllib

from sphverify.config import ConfigError

from .study import COMBINED_FILE, CONVERGENCE_FILE, RUNS_DIR, Study, check_parallelism, load_study, plan_runs, run_file_name, threads_per_run
from .executors import rerun_reason, run_study
from .study import run_path
from .combine import run_string

# the package's parts, re-exported so that ``sphverify.sweep.X`` keeps working
from .study import *  # noqa: E402,F401,F403
from .executors import *  # noqa: E402,F401,F403
from .combine import *  # noqa: E402,F401,F403
from .study import _SAFE_NAME, _study_points  # noqa: E402,F401
from .executors import _run_in_processes, _run_on_dask, _result_or_error  # noqa: E402,F401
from .combine import _on_normalised_grid  # noqa: E402,F401


def _parser():
    p = argparse.ArgumentParser(prog="sphverify sweep", allow_abbrev=False,
                                description="Run a study (a TOML file of fixed options and swept axes).")
    p.add_argument("study", help="study file, e.g. studies/taylor_green_quick.toml")
    p.add_argument("--jobs", type=int, default=None, help="parallel local processes (default 1)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask distributed cluster at ADDRESS instead of local processes")
    p.add_argument("--force", action="store_true", help="rerun finished runs too")
    p.add_argument("--output", default=None, help="output folder (default: the study's)")
    p.add_argument("--dry-run", action="store_true", help="validate and list the runs, run nothing")
    p.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    p.add_argument("--allow-large", action="store_true",
                   help="run past the cost limits (study points, particles, memory, steps, hours; see README)")
    p.add_argument("--overwrite", action="store_true",
                   help="write into an output folder that holds another study's combined dataset, or replace "
                        "files there that sphverify did not write")
    return p


# Documented limit of points per study (past it: --allow-large). Planning costs ~1 ms per point
# (validation and cost estimate, measured), so 10,000 points are planned in seconds.
MAX_STUDY_POINTS = 10_000


def count_study_points(path) -> int | None:
    """Upper bound of a study file's points from its TOML alone (product of the [sweep] lists
    plus the combinations and path resolutions), before any point is built; None if the file
    does not parse (load_study then reports it)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    sweep = data.get("sweep", {})
    n = 0
    if isinstance(sweep, dict) and sweep:
        n = 1
        for values in sweep.values():
            n *= len(values) if isinstance(values, list) else 1
    combos = data.get("combination", [])
    n += len(combos) if isinstance(combos, list) else 0
    conv = data.get("convergence", {})
    paths = conv.get("path", []) if isinstance(conv, dict) else []
    if isinstance(paths, list):
        n += sum(len(p.get("resolutions", [])) for p in paths if isinstance(p, dict)
                 and isinstance(p.get("resolutions", []), list))
    return n


def check_study_output(study: Study, overwrite: bool):
    """The output folder must be a writable folder (or creatable), and must not hold a
    combined dataset of another study, or a combined dataset or convergence table sphverify
    did not write (``sphverify.ownership``), unless --overwrite."""
    from sphverify.io import check_output, check_writable_folder
    from sphverify.ownership import check_name_length, check_replace

    out = Path(study.output)
    if not str(study.output).strip():
        raise ConfigError("--output: an empty path; give a folder")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"output: {str(out)!r} is a file, not a folder")
    if (out / RUNS_DIR).exists() and not (out / RUNS_DIR).is_dir():
        raise ConfigError(f"output: {str(out / RUNS_DIR)!r} is a file, not a folder")
    check_writable_folder(out, "output")
    combined = out / COMBINED_FILE
    table = out / CONVERGENCE_FILE
    from sphverify.ownership import is_ours, sidecar_path

    # a convergence table from before the sidecar records existed, beside this study's own
    # combined dataset (its provenance: written_by and the study's name) is the sweep's
    legacy = (table.is_file() and not sidecar_path(table).exists() and is_ours(combined)
              and _study_of(combined) == study.name)
    if not legacy:
        check_replace(table, "output", overwrite=overwrite, dataset=False)
    if combined.exists():
        check_output(combined, "output", (".nc",), replace_own=True, overwrite=overwrite)
        other = None
        with contextlib.suppress(Exception):
            import netCDF4

            with netCDF4.Dataset(combined) as d:
                other = d.getncattr("study") if "study" in d.ncattrs() else None
        if other is not None and other != study.name and not overwrite:
            raise ConfigError(f"output: {str(out)!r} holds the results of study {other!r}, not {study.name!r}; "
                              "choose another --output or pass --overwrite")
    check_name_length(combined, "output")


# a Dask scheduler address: tcp://host:port (or another of distributed's protocols), host:port,
# or a scheduler file; anything else is refused before Dask is asked
_SCHEDULER_ADDRESS = re.compile(r"^((tcp|tls|ucx|ws|wss|inproc)://)?[A-Za-z0-9_.\-\[\]:]+:\d{1,5}$")


SCHEDULER_CONNECT_TIMEOUT_S = 10.0  # a scheduler answers in milliseconds; 10 s allows a slow network


def check_scheduler(address, connect: bool) -> None:
    """``--scheduler``: a well-formed address (and, with ``connect``, a scheduler that answers
    within 10 s), checked before any run; the one-line error names the address."""
    if address is None:
        return
    if not _SCHEDULER_ADDRESS.match(address):
        raise ConfigError(f"--scheduler: {address!r} is not a scheduler address; give tcp://HOST:PORT or HOST:PORT")
    try:
        from dask.distributed import Client
    except ImportError:
        raise ConfigError("--scheduler: needs dask.distributed (pip install 'dask[distributed]')") from None
    if connect:
        try:
            with Client(address, timeout=SCHEDULER_CONNECT_TIMEOUT_S):
                pass
        except Exception as e:  # OSError, TimeoutError, CommClosedError: none reachable
            raise ConfigError(f"--scheduler: no Dask scheduler answers at {address!r} "
                              f"({type(e).__name__}: {str(e).splitlines()[0][:120] if str(e) else ''})") from None


def _study_of(combined) -> str | None:
    with contextlib.suppress(Exception):
        import netCDF4

        with netCDF4.Dataset(combined) as d:
            return str(d.getncattr("study")) if "study" in d.ncattrs() else None
    return None


def check_run_files(study: Study, runs, overwrite: bool):
    """Every run file the sweep will write: a name that fits the folder's limit, and no file at
    its place that sphverify did not write (replaced only with --overwrite)."""
    from sphverify.ownership import check_name_length, check_replace

    for run in runs:
        path = run_path(study, run)
        check_name_length(path, "output")
        check_replace(path, "output", overwrite=overwrite, dataset=False)


def check_study_cost(study: Study, runs, allow_large: bool):
    """Every run's cost estimate within the limits (cost.check_cost), and room on the disk
    for all run files and the combined dataset."""
    from sphverify.runargs import dataset_size_estimate
    from sphverify.cost import check_cost
    from sphverify.io import check_writable_folder

    total = 0
    for run in runs:
        if getattr(study.case, "runner", None):  # another code's run: its cost is its own
            total += 64_000 + (run.config.n_outputs + 1) * 40 * 8
            continue
        label = ", ".join(f"{k}={v}" for k, v in run.point.items())
        cost = check_cost(study.case, run.config, allow_large=allow_large, where=f"{study.source}: run {label}")
        total += dataset_size_estimate(run.config, cost)
    check_writable_folder(study.output, "output", estimate_bytes=2 * total)


def cli_main(argv: list[str]) -> int:
    """``sphverify sweep STUDY [--jobs N] [--scheduler ADDRESS] [--force] [--output DIR]``.
    Exit 0 when every run is ok, 3 when some run failed (recorded in the combined dataset)."""
    from sphverify.cost import allow_large_from_env

    args = _parser().parse_args(argv)
    allow_large = args.allow_large or allow_large_from_env()
    n_points = count_study_points(args.study)
    if n_points is not None and n_points > MAX_STUDY_POINTS and not allow_large:
        raise ConfigError(f"{Path(args.study).name}: {n_points:,} study points, above the limit of "
                          f"{MAX_STUDY_POINTS:,}; pass --allow-large (or set SPHVERIFY_ALLOW_LARGE=1) to plan them")
    from sphverify.runargs import user_code

    study = user_code(load_study, args.study, output=args.output)  # a case file's prints go to stderr
    check_study_output(study, args.overwrite)
    jobs = check_parallelism(study, args.jobs, args.scheduler)
    check_scheduler(args.scheduler, connect=not args.dry_run)
    planned = user_code(plan_runs, study, threads_per_run(study, jobs, args.scheduler is not None))
    check_run_files(study, planned, args.overwrite)
    user_code(check_study_cost, study, planned, allow_large)
    from sphverify.runargs import check_cache_folder

    check_cache_folder()
    if args.dry_run:
        for run in planned:
            reason = rerun_reason(run_path(study, run), run)
            print(f"{'done' if reason is None else 'todo'}  {run_path(study, run)}" + (f"  ({reason})" if reason else ""))
        return 0
    t0 = time.perf_counter()
    result = user_code(run_study, study, jobs=args.jobs, scheduler=args.scheduler, force=args.force,
                       progress=not args.quiet)
    for name, reason in result.rerun_reasons.items():
        if reason not in ("missing", "forced"):
            print(f"sphverify: reran {name}: {reason}", file=sys.stderr)
    print(json.dumps({"study": study.name, "combined": str(result.combined_path), "runs": len(study.points),
                      "ran": len(result.ran), "skipped": len(result.skipped), "failed": result.failed,
                      "wall_time_s": round(time.perf_counter() - t0, 3)}))
    if result.convergence is not None:
        from sphverify.convergence import format_order_table

        print(format_order_table(result.convergence))
    points = {run_file_name(study.case.name, p): p for p in study.points}
    for name in result.failed:
        print(f"sphverify: run {name} failed: {run_string(result.combined, points[name], 'error')}", file=sys.stderr)
    return 3 if result.failed else 0


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
