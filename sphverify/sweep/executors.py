"""Running the planned runs: one run (never raises), the local, process-pool and Dask
executors, signals, reuse and the output lock, and ``run_study``."""
from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
import xarray as xr
from sphverify.config import ConfigError, RunConfig
from sphverify.cases import load_case
from sphverify.io import read_dataset, write_dataset
from sphverify.progress import SweepProgress, note_kept
from sphverify.provenance import provenance
from sphverify.runargs import user_code
from sphverify.runner import run_case
from sphverify.provenance import code_key
from sphverify.results import config_dict

from .combine import combine_study, run_string
from .study import COMBINED_FILE, CONFIG_KEYS_NOT_AFFECTING_RESULTS, CONVERGENCE_FILE, LOCK_FILE, PlannedRun, RUNS_DIR, Study, check_parallelism, plan_runs, run_path, threads_per_run


def execute_run(task: dict) -> xr.Dataset:
    """Run ``task`` = {"case": spec, "options": dict, "name": str} and return its dataset.
    A run that raises (bad configuration at run time, solver error) gives a dataset with
    status "error" and the message instead; an unstable run has status "unstable" (run_case)."""
    config_json = json.dumps({"case": task["case"], **task["options"]}, sort_keys=True, default=str)
    try:
        if task.get("runner"):  # another code's run, scored (sphverify.external.runners)
            from sphverify.external.runners import execute

            ds = user_code(execute, task)
            ds.attrs.setdefault("error", "")
            return ds
        # the case's own prints go to stderr, in a worker process too: never onto the sweep's JSON line
        case = user_code(load_case, task["case"])
        config = RunConfig.build(case, **task["options"])
        config_json = json.dumps(config.resolved(), sort_keys=True)
        ds = user_code(run_case, case, config)
        ds.attrs.setdefault("error", "")
        return ds
    except Exception as e:  # recorded, not raised: the sweep must go on and keep the message
        return error_dataset(task, f"{type(e).__name__}: {e}", config_json)


def error_dataset(task: dict, message: str, config_json: str | None = None) -> xr.Dataset:
    """The record of a run that raised: no data, status "error", the message and config."""
    config_json = config_json or json.dumps({"case": task["case"], **task["options"]}, sort_keys=True, default=str)
    return xr.Dataset(attrs={"status": "error", "error": message, "failure": "{}", "config": config_json,
                             "run_name": task["name"], **provenance(task["options"].get("threads"))})


def _run_in_process(tasks, on_result):
    for i, task in enumerate(tasks):
        on_result(task, execute_run(task))
        note_kept(f"{i + 1} of {len(tasks)} runs finished and written (a rerun of the sweep skips them)", key="sweep")


def _worker_init(parent_pid: int):
    """Each local worker: ignores Ctrl-C (the sweep process decides: it keeps the finished
    runs and stops the workers) and dies with the sweep process, also on SIGKILL (Linux
    parent-death signal, plus a watchdog polling the parent for other systems)."""
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watchdog():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, name="sphverify-parent-watchdog", daemon=True).start()


def _stop_processes(processes):
    """Kill the given worker processes and reap them (no orphan outlives the sweep)."""
    for proc in processes:
        with contextlib.suppress(Exception):
            if proc.is_alive():
                proc.kill()
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(timeout=5)


def _keep_finished(futures, reported, on_result):
    """On an interruption: write every run a worker had finished but not yet reported."""
    for fut, task in futures.items():
        if fut in reported or not fut.done() or fut.cancelled():
            continue
        with contextlib.suppress(Exception):
            if fut.exception() is None:
                on_result(task, fut.result())
                reported.add(fut)


def _run_in_processes(tasks, jobs, on_result):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: Numba's thread pool and netCDF/HDF5 state do not survive a fork
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    futures, reported = {}, set()
    try:
        futures = {pool.submit(execute_run, task): task for task in tasks}
        for fut in as_completed(futures):
            on_result(futures[fut], _result_or_error(fut, futures[fut]))
            reported.add(fut)
            note_kept(f"{len(reported)} of {len(tasks)} runs finished and written (a rerun of the sweep "
                      "skips them)", key="sweep")
    except BaseException:  # Ctrl-C, SIGTERM (raised as KeyboardInterrupt by the CLI), an error
        processes = list(getattr(pool, "_processes", {}).values())
        _keep_finished(futures, reported, on_result)
        note_kept(f"{len(reported)} of {len(tasks)} runs finished and written (a rerun of the sweep "
                  "skips them); the running ones were stopped", key="sweep")
        pool.shutdown(wait=False, cancel_futures=True)
        _stop_processes(processes)
        raise
    pool.shutdown(wait=True)


def _run_on_dask(tasks, address, on_result):
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler: needs dask.distributed (pip install 'dask[distributed]')") from None
    with Client(address) as client:
        # pure=False: a rerun must execute again, not reuse a result the cluster still holds
        futures = {client.submit(execute_run, task, pure=False): task for task in tasks}
        reported = set()
        try:
            for fut in as_completed(list(futures)):
                on_result(futures[fut], _result_or_error(fut, futures[fut]))
                reported.add(fut)
                note_kept(f"{len(reported)} of {len(tasks)} runs finished and written", key="sweep")
        except BaseException:
            for fut, task in futures.items():
                if fut not in reported and fut.status == "finished":
                    with contextlib.suppress(Exception):
                        on_result(task, fut.result())
                        reported.add(fut)
            with contextlib.suppress(Exception):
                client.cancel([f for f in futures if f not in reported])
            note_kept(f"{len(reported)} of {len(tasks)} runs finished and written; the others were cancelled",
                      key="sweep")
            raise


def _result_or_error(fut, task):
    """A future's dataset; a crashed worker (killed process, lost Dask worker) is an error run."""
    try:
        return fut.result()
    except Exception as e:
        return error_dataset(task, f"worker failed: {type(e).__name__}: {e}")


@dataclass
class SweepResult:
    combined: xr.Dataset
    combined_path: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    rerun_reasons: dict = field(default_factory=dict)  # run name -> why it was (re)run
    convergence: object = None  # pandas DataFrame when the study has [convergence]


def comparable_config(config_json: str) -> dict:
    """A resolved config without the keys that do not change a run's numbers."""
    d = config_dict(config_json)
    for k in CONFIG_KEYS_NOT_AFFECTING_RESULTS:
        d.pop(k, None)
    return d


def rerun_reason(path: Path, run: PlannedRun) -> str | None:
    """None when ``path`` holds a successful run of exactly this configuration and code key
    (``sphverify.provenance.code_key``), else why the run must be (re)done: "missing",
    "unreadable: ...", "status unstable", "config changed", "code changed (solver, ...)"."""
    if not path.is_file():
        return "missing"
    try:
        ds = read_dataset(path)
    except ValueError as e:  # the rewrite is atomic, so rerunning is safe
        return f"unreadable: {e}"
    if ds.attrs.get("status") != "ok":
        return f"status {ds.attrs.get('status')}"
    try:
        same = comparable_config(ds.attrs["config"]) == comparable_config(json.dumps(run.config.resolved()))
    except (KeyError, ValueError):
        same = False
    if not same:
        return "config changed"
    return code_change(ds.attrs, code_key(run.case_spec))


def code_change(attrs: dict, key: dict) -> str | None:
    """None when a run's recorded code key equals ``key``, else what changed."""
    if attrs.get("code_key") == key["code_key"]:
        return None
    if "code_key" not in attrs:
        return "code changed (the run file has no code key)"
    changed = [name for name, k in (("solver", "solver_hash"), ("harness", "harness_hash"),
                                    ("case file", "case_hash")) if attrs.get(k) != key[k]]
    return f"code changed ({', '.join(changed) or 'code key'})"


@contextlib.contextmanager
def output_lock(output: Path):
    """Exclusive lock of an output folder (released by the OS even on SIGKILL)."""
    output.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # no flock (Windows): no protection against concurrent sweeps
        yield
        return
    with open(output / LOCK_FILE, "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"output: another sweep is writing to {output}") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def remove_stale_temporaries(runs_dir: Path):
    """Temporary files of writes interrupted by a kill (write_dataset's ``.NAME.nc.*.tmp``) in
    the runs folder and in the study folder above it (``combined.nc``'s); safe under the
    output lock, which no other writer holds."""
    for folder in (runs_dir, runs_dir.parent):
        if folder.is_dir():
            for tmp in folder.glob(".*.nc.*.tmp"):
                tmp.unlink(missing_ok=True)


def run_study(study: Study, jobs: int | None = None, scheduler: str | None = None, force: bool = False,
              progress: bool = True) -> SweepResult:
    """Run every missing or failed run of ``study`` (all with ``force``), write each run file
    as it finishes, then the combined dataset; returns what ran, was skipped or failed."""
    jobs = check_parallelism(study, jobs, scheduler)
    runs = plan_runs(study, threads_per_run(study, jobs, scheduler is not None))
    result = SweepResult(combined=None, combined_path=study.output / COMBINED_FILE)
    runs_dir = study.output / RUNS_DIR
    with output_lock(study.output):
        runs_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(runs_dir)
        todo = []
        for run in runs:
            reason = "forced" if force else rerun_reason(run_path(study, run), run)
            if reason is None:
                result.skipped.append(run.name)
            else:
                todo.append(run)
                result.rerun_reasons[run.name] = reason
        by_name = {r.name: r for r in todo}
        bar = SweepProgress(f"sweep {study.name}", len(todo), skipped=len(result.skipped),
                            metric=(study.convergence or {}).get("metric"), enabled=progress)

        def on_result(task, ds):
            ds.attrs["run_name"] = task["name"]
            write_dataset(ds, run_path(study, by_name[task["name"]]))
            result.ran.append(task["name"])
            bar.run_done(task["name"], ds)

        tasks = [{"case": study.case_spec, "options": r.options, "name": r.name,
                  "runner": getattr(study.case, "runner", None),
                  "study_dir": getattr(study.case, "study_dir", None)} for r in todo]
        if tasks:
            if scheduler is not None:
                _run_on_dask(tasks, scheduler, on_result)
            elif jobs > 1 and len(tasks) > 1:
                _run_in_processes(tasks, jobs, on_result)
            else:
                _run_in_process(tasks, on_result)
        result.combined = combine_study(study, runs)
        write_dataset(result.combined, result.combined_path)
        if study.convergence is not None:
            from sphverify.convergence import convergence_from_study

            try:
                result.convergence = convergence_from_study(result.combined)
            except ValueError as e:
                raise ConfigError(f"{study.source}: [convergence] {e} (the runs and {COMBINED_FILE} are saved)") from None
            from sphverify.io import atomic_write

            # atomically, with the record that marks it as sphverify's (sphverify.ownership)
            atomic_write(study.output / CONVERGENCE_FILE, result.convergence.to_csv(index=False), record=True)
    result.failed = [r.name for r in runs if run_string(result.combined, r.point) != "ok"]
    return result

# names defined later in the package (imported last: no import cycle at load time)
