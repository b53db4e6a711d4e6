"""Command line: ``sphverify run | cases | consistency | ...`` (``sphverify CMD --help``).

Errors by meaning (``main``): a bad input (option, key, file) is one line naming it and exit 2;
an interruption (Ctrl-C, SIGTERM, SIGHUP) exits 130 (143 for SIGTERM) saying what was kept; a
closed output pipe ends quietly (141); anything else is a bug: the traceback, a request to
report it, exit 70. Every output path is checked before any work (``OUTPUT_OPTIONS``); an
existing dataset is replaced only with ``--overwrite``; no option may be abbreviated.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from pathlib import Path

from sphverify.config import ConfigError, RunConfig
from sphverify.runargs import (  # noqa: F401 (the old names, for callers of the cli module)
    CACHE_NEEDS_BYTES, RUN_FLAGS, add_option as _add_option, check_cache_folder, dataset_size_estimate,
    run_parser as _run_parser, user_code)

EXIT_USAGE = 2
EXIT_RUN_FAILED = 3
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
EXIT_BROKEN_PIPE = 141

# global flags main() takes out of the argv of commands whose own parser does not know them
OVERWRITE_FLAG = "--overwrite"
# output options of the commands not parsed here: option -> (suffixes, kind). kind "dataset":
# an existing file needs --overwrite; "artefact": a figure/table/report sphverify wrote is
# regenerated in place. Checked before the command starts (check_command_outputs).
OUTPUT_OPTIONS = {
    "stability": {"--out": ((".nc",), "dataset"), "--figure": ((".png",), "artefact")},
    "workprecision": {"--out": ((".nc",), "dataset"), "--figure": ((".png",), "artefact"),
                      "--physics-cost": ((".nc",), "dataset")},
    "consistency": {"--out": ((".nc",), "dataset"), "--table": ((".md",), "artefact")},
    "report": {"--out-html": ((".html",), "artefact"), "--out-pdf": ((".pdf",), "artefact")},
}
SPHVERIFY_PACKAGES = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "solver")


class UsageError(ConfigError):
    """A command line argparse refuses (unknown option, missing value, abbreviation)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM / SIGHUP, handled like Ctrl-C so that finished work is kept."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _checkpoint_config_path(checkpoint: Path) -> Path:
    return checkpoint.with_name(checkpoint.name + ".config.json")


def _prepare_checkpoint(args, config, out) -> Path | None:
    """Validate --checkpoint/--resume before any work; a resumed checkpoint must come from
    the same configuration (threads aside), recorded next to it."""
    from sphverify.io import check_writable_folder

    if args.checkpoint is None:
        if args.resume:
            raise ConfigError("--resume: needs --checkpoint PATH (the checkpoint to continue from)")
        return None
    path = Path(args.checkpoint)
    if not args.checkpoint.strip() or path.suffix != ".npz":
        raise ConfigError(f"--checkpoint: {args.checkpoint!r} must be a file name ending in .npz")
    if path.is_dir():
        raise ConfigError(f"--checkpoint: {args.checkpoint!r} is a directory; give a file name")
    if os.path.abspath(path) == os.path.abspath(out):
        raise ConfigError("--checkpoint: must differ from --out")
    if config.snapshots > 0:
        raise ConfigError("--checkpoint: not available with --snapshots (snapshots are not kept in a checkpoint)")
    mine = config.resolved()
    mine.pop("threads", None)
    sidecar = _checkpoint_config_path(path)
    if args.resume:
        if not path.is_file():
            raise ConfigError(f"--resume: checkpoint {args.checkpoint!r} does not exist")
        try:
            theirs = json.loads(sidecar.read_text())
        except (OSError, ValueError):
            raise ConfigError(f"--resume: {str(sidecar)!r} (the checkpoint's configuration) is missing or "
                              "unreadable; cannot tell whether the checkpoint belongs to this run") from None
        theirs.pop("threads", None)
        if theirs != mine:
            diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise ConfigError(f"--resume: checkpoint {args.checkpoint!r} was made by a different configuration "
                              f"(differs in {', '.join(diff)})")
        try:
            import numpy as np

            with np.load(path, allow_pickle=False) as z:
                z["meta"]
        except Exception as e:
            raise ConfigError(f"--resume: checkpoint {args.checkpoint!r} is not readable "
                              f"({type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''})") from None
    elif path.exists():
        raise ConfigError(f"--checkpoint: {args.checkpoint!r} exists; pass --resume to continue from it, "
                          "or remove it to start over")
    from sphverify.ownership import check_name_length

    check_name_length(sidecar, "--checkpoint")  # its configuration record is the longer name
    check_writable_folder(path.parent, "--checkpoint")
    return path


_RUN_SWITCHES = ("--quiet", "--overwrite", "--allow-large", "--resume", "-h", "--help")


def _positional_case(argv):
    """The case argument of ``run`` wherever it stands: the first token that is neither an
    option nor an option's value (every option except the switches takes one value)."""
    skip = False
    for a in argv:
        if skip:
            skip = False
        elif a.startswith("-") and len(a) > 1:
            skip = "=" not in a and a not in _RUN_SWITCHES
        else:
            return a
    return None


def _default_outputs_within_steps(case, config):
    """``cost.default_outputs_within_steps`` (kept under its old name)."""
    from sphverify.cost import default_outputs_within_steps

    return default_outputs_within_steps(case, config)


def cmd_run(argv):
    from sphverify.startup import skip_dask_in_this_process

    skip_dask_in_this_process()  # before anything imports xarray (0.5-0.6 s of start-up)
    from sphverify.cases import load_case
    from sphverify.config import validate_case_parameters
    from sphverify.cost import check_cost
    from sphverify.io import check_output, write_dataset
    from sphverify.progress import ProgressBar, note_kept
    from sphverify.runner import run_case

    # two passes: the case (a name or a file) decides which parameters exist
    case_arg = _positional_case(argv)
    case = None
    if case_arg is not None:
        try:
            case = user_code(load_case, case_arg)
            validate_case_parameters(case, source=case_arg)
        except ConfigError as e:
            if "-h" not in argv and "--help" not in argv:
                raise
            print(f"note: {e}", file=sys.stderr)
            case = None
    args = _run_parser(case).parse_args(argv)
    if case is None:  # --help with a bad case was handled by argparse; a bad case is an error
        case = user_code(load_case, args.case)
    values = {k: v for k, v in vars(args).items() if k not in RUN_FLAGS and v is not None}
    config = user_code(RunConfig.build, case, **values)
    if "n_outputs" not in values:  # the default output count never asks for outputs between steps
        config = user_code(_default_outputs_within_steps, case, config)
    cost = user_code(check_cost, case, config, allow_large=args.allow_large)
    check_cache_folder()
    inputs = [args.case] if args.case.endswith(".py") else []
    if args.checkpoint and args.resume:
        inputs.append(args.checkpoint)
    out = check_output(args.out, "--out", (".nc",), overwrite=args.overwrite, inputs=inputs,
                       estimate_bytes=dataset_size_estimate(config, cost) * (3 if config.snapshots else 1))
    if config.snapshots > 0:  # the VTK files beside the dataset: checked like any output
        from sphverify.runner import vtk_path

        for k in range(config.snapshots):
            check_output(vtk_path(out.with_suffix(""), k), "--snapshots", (".vtu",), overwrite=args.overwrite,
                         replace_own=True)
    checkpoint = _prepare_checkpoint(args, config, out)
    if checkpoint is not None:
        sidecar = _checkpoint_config_path(checkpoint)
        if not args.resume:
            sidecar.parent.mkdir(parents=True, exist_ok=True)
            sidecar.write_text(json.dumps(config.resolved(), sort_keys=True))
        note_kept(f"checkpoint {checkpoint} holds the state at the last output; continue with the same "
                  f"command plus --resume")
    else:
        note_kept(f"nothing was written to {args.out} (use --checkpoint PATH.npz to keep partial runs)")
    progress = None if args.quiet else ProgressBar(label=case.name)
    ds = user_code(run_case, case, config, progress=progress,
                   checkpoint=None if checkpoint is None else str(checkpoint))
    bad = [m for m in ds.attrs.get("non_finite_metrics", "").split(", ") if m]  # listed by run_case
    write_dataset(ds, out)
    from sphverify.progress import clear_kept

    clear_kept()
    if config.snapshots > 0:
        from sphverify.runner import export_vtk

        export_vtk(ds, Path(args.out).with_suffix(""))
    failure = json.loads(ds.attrs.get("failure") or "{}")
    if str(failure.get("reason", "")).startswith("case "):  # the user's metrics/summary raised
        kept = f"the series up to t = {failure['time']:.4g} is in {args.out}" if ds.sizes.get("time", 0) else \
            f"nothing was recorded ({args.out} has the run's attributes)"
        print(f"sphverify: {Path(failure['file']).name}, line {failure['line']}: {failure['error']} "
              f"(in the case's {failure['reason'].split()[1]}; {kept})", file=sys.stderr)
        return 2
    summary = {k: float(ds[k]) for k in ds.data_vars if ds[k].ndim == 0}
    last = {k: float(ds[k][-1]) for k in ("velocity_error_l1", "energy_balance_residual") if k in ds and ds[k].size}
    print(json.dumps({"out": args.out, "status": ds.attrs["status"], "n_particles": ds.attrs["n_particles"],
                      "n_steps": ds.attrs["n_steps"], "wall_time_s": round(ds.attrs["wall_time_s"], 3),
                      **summary, **{f"final_{k}": v for k, v in last.items()}}))
    fitted = [k for k in summary if any(w in k for w in ("rate", "frequency", "period")) and not k.endswith("_exact")]
    n_times = ds.sizes.get("time", 0)
    if fitted and n_times < MIN_FIT_OUTPUTS:  # a fit through 2-3 points measures the start-up, not the rate
        print(f"sphverify: warning: {', '.join(fitted)} fitted from {n_times} output times; at least "
              f"{MIN_FIT_OUTPUTS} are needed for a measurement (use --n-outputs {MIN_FIT_OUTPUTS} or more)",
              file=sys.stderr)
    if ds.attrs["status"] == "nan-metric":
        print(f"sphverify: run finished but metric(s) {', '.join(bad)} are NaN or infinite (status nan-metric; "
              f"the series is in {args.out})", file=sys.stderr)
        return EXIT_RUN_FAILED
    if ds.attrs["status"] != "ok":
        print(f"sphverify: run stopped: {json.loads(ds.attrs['failure'])}", file=sys.stderr)
        return EXIT_RUN_FAILED
    return 0


def cmd_cases(argv):
    from sphverify.cases import builtin_cases, load_case

    argparse.ArgumentParser(prog="sphverify cases", description="List the built-in cases.",
                            allow_abbrev=False).parse_args(argv)
    for name in builtin_cases():
        c = load_case(name)
        params = ", ".join(f"--{o.name.replace('_', '-')} (default {o.default})" for o in c.parameters)
        print(f"{name:20s} {c.description}; t_end {c.default_t_end}; {params}")
    return 0


COMMANDS = {"run": cmd_run, "cases": cmd_cases}
# subcommands of other modules, imported only when invoked (``sphverify cases`` must not pay for
# matplotlib, scipy or dask): name -> module with ``cli_main(argv)`` or ``add_cli(subparsers)``
EXTRA_COMMANDS = {"sweep": "sphverify.sweep", "check": "sphverify.check", "convergence": "sphverify.convergence",
                  "consistency": "sphverify.consistency", "stability": "sphverify.stability",
                  "workprecision": "sphverify.bench.workprecision", "report": "sphverify.report",
                  # another code's particles judged by a case's metrics (docs/external_codes.md)
                  "score": "sphverify.external.score"}


def _lazy_command(modname):
    def handler(argv):
        import importlib

        module = importlib.import_module(modname)
        if hasattr(module, "cli_main"):
            return module.cli_main(argv)
        return _argparse_command(module)(argv)

    return handler


def _extra_commands():
    """Subcommands contributed by other modules (loaded when called)."""
    return {name: _lazy_command(mod) for name, mod in EXTRA_COMMANDS.items()}


def _argparse_command(module):
    """Adapt a module that registers an argparse subparser (``add_cli(subparsers)``)."""
    name = module.__name__.rsplit(".", 1)[-1]

    def handler(argv):
        parser = argparse.ArgumentParser(prog="sphverify", allow_abbrev=False)
        sub = parser.add_subparsers(dest="command")
        module.add_cli(sub)
        args = parser.parse_args([name, *argv])
        result = args.func(args) if hasattr(args, "func") else args.handler(args)
        return int(result or 0)

    return handler


# --------------------------------------------------------------------------------------------
# Outputs of the commands parsed elsewhere, checked before they start


# fewer output times than this and a rate, frequency or period fitted to the series is no
# measurement (the fit follows the start-up transient; measured: decay_rate_ratio -0.1 from 3 times)
MIN_FIT_OUTPUTS = 10


def _option_values(argv, option):
    """Values of ``option`` in ``argv`` (``--opt V`` and ``--opt=V``), in order."""
    values = []
    for i, a in enumerate(argv):
        if a == option and i + 1 < len(argv):
            values.append(argv[i + 1])
        elif a.startswith(option + "="):
            values.append(a[len(option) + 1:])
    return values


def check_command_outputs(cmd, argv, overwrite):
    """Every output path of ``cmd`` (given or default) checked by ``io.check_output``; two
    outputs of one command may not be the same file."""
    from sphverify.io import check_output

    spec = OUTPUT_OPTIONS.get(cmd)
    if not spec or "-h" in argv or "--help" in argv:
        return
    paths = {}
    for option, (suffixes, kind) in spec.items():
        for value in _option_values(argv, option):
            paths[option] = value
    if cmd == "report":  # defaults next to the reports folder
        reports = (_option_values(argv, "--reports") or ["reports"])[-1]
        paths.setdefault("--out-html", str(Path(reports) / "index.html"))
        paths.setdefault("--out-pdf", str(Path(reports) / "report.pdf"))
    if cmd == "consistency" and "--out" in paths and "--table" not in paths and paths["--out"].strip():
        paths["--table"] = str(Path(paths["--out"]).with_suffix(".md"))
    seen = {}
    for option, value in paths.items():
        suffixes, kind = spec[option]
        key = os.path.abspath(value) if value.strip() else value
        if key in seen:
            raise ConfigError(f"{option}: {value!r} is also given as {seen[key]}; each output needs its own file")
        seen[key] = option
        check_output(value, option, suffixes, overwrite=overwrite, replace_own=(kind == "artefact"))


# --------------------------------------------------------------------------------------------
# Error handling by meaning


@contextlib.contextmanager
def strict_argparse():
    """During a command: no option abbreviations (``--re`` is not ``--resolution``) and
    argparse errors as one-line ``UsageError`` instead of usage text + exit."""
    cls = argparse.ArgumentParser
    orig_parse, orig_error = cls.parse_known_args, cls.error

    def parse_known_args(self, args=None, namespace=None):
        self.allow_abbrev = False
        return orig_parse(self, args, namespace)

    def error(self, message):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")

    cls.parse_known_args, cls.error = parse_known_args, error
    try:
        yield
    finally:
        cls.parse_known_args, cls.error = orig_parse, orig_error


@contextlib.contextmanager
def signals_as_interrupts():
    """SIGTERM and SIGHUP raise ``Terminated`` (a KeyboardInterrupt) in the main thread, so
    that the same cleanup as Ctrl-C runs: finished work written, worker processes stopped."""
    def handler(signum, frame):
        raise Terminated(signum)

    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            try:
                previous[sig] = signal.signal(sig, handler)
            except (ValueError, OSError):  # not the main thread
                pass
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def _user_code_frame(exc):
    """(file, line) of the innermost frame of ``exc`` in a file outside sphverify, solver, the
    standard library and site-packages, i.e. the user's case file; None if there is none."""
    import sysconfig
    import traceback

    if isinstance(exc, SyntaxError) and exc.filename and not _is_library_file(exc.filename, sysconfig):
        return exc.filename, exc.lineno
    frames = traceback.extract_tb(exc.__traceback__)
    for fr in reversed(frames):
        if not _is_library_file(fr.filename, sysconfig):
            return fr.filename, fr.lineno
    return None


def _is_library_file(filename, sysconfig):
    if not filename or filename.startswith("<"):
        return True
    path = Path(filename).resolve()
    roots = [*SPHVERIFY_PACKAGES]
    for key in ("stdlib", "platstdlib", "purelib", "platlib"):
        with contextlib.suppress(KeyError):
            roots.append(Path(sysconfig.get_paths()[key]).resolve())
    return any(path == r or r in path.parents for r in roots) or "site-packages" in path.parts


def _explicit_raise_in_package(exc) -> bool:
    """True when ``exc`` was raised by a ``raise`` statement in sphverify or solver: a message
    written for the user, not a failure inside a library."""
    import linecache
    import traceback

    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return False
    last = frames[-1]
    path = Path(last.filename).resolve()
    if not any(path == r or r in path.parents for r in SPHVERIFY_PACKAGES):
        return False
    return "raise" in (linecache.getline(last.filename, last.lineno) or last.line or "")


def _one_line(exc) -> str:
    text = str(exc).strip()
    return " ".join(text.split()) if text else type(exc).__name__


def _error(message) -> int:
    print(f"sphverify: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _quiet_stdout():
    """After a closed pipe: send further output to /dev/null so the exit flush cannot fail."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


def _interrupted(exc) -> int:
    from sphverify.progress import kept

    what = "terminated" if isinstance(exc, Terminated) else "interrupted"
    notes = kept()
    print(f"\nsphverify: {what}; " + ("; ".join(notes) if notes else "nothing was written"), file=sys.stderr)
    return EXIT_TERMINATED if isinstance(exc, Terminated) and exc.signum == signal.SIGTERM else EXIT_INTERRUPTED


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        code = _main(argv)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE


def _main(argv):
    from sphverify.progress import clear_kept

    clear_kept()
    try:
        commands = {**COMMANDS, **_extra_commands()}
    except Exception:
        import traceback

        traceback.print_exc()
        print("sphverify: internal error while loading the commands; please report it", file=sys.stderr)
        return EXIT_INTERNAL
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: sphverify {" + ",".join(commands) + "} ...\n\n"
              "  run          run one case, write a dataset (sphverify run --help)\n"
              "  cases        list the built-in cases\n"
              + "".join(f"  {c:12s} see sphverify {c} --help\n" for c in commands if c not in COMMANDS)
              + "\n  --overwrite  (any command) replace existing output datasets\n"
                "exit codes: 0 ok, 1 checks failed, 2 bad input, 3 a run failed, 70 internal error, "
                "130 interrupted, 143 terminated\n")
        return 0
    cmd, rest = argv[0], argv[1:]
    if cmd not in commands:
        return _error(f"unknown command {cmd!r}; choose from {', '.join(commands)}")

    def call():
        args = rest
        if cmd in OUTPUT_OPTIONS:
            overwrite = OVERWRITE_FLAG in args
            args = [a for a in args if a != OVERWRITE_FLAG]
            check_command_outputs(cmd, args, overwrite)
        return commands[cmd](args)

    return _classified(call)


def guarded_main(fn, argv=None) -> int:
    """A module entry point (``python -m sphverify.bench.goals ...``) with the command line's
    rules: no abbreviations, errors by meaning (one line and exit 2 for bad input)."""
    from sphverify.progress import clear_kept

    clear_kept()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        code = _classified(lambda: fn(argv))
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE


def _classified(call) -> int:
    """Run ``call()`` under strict argparse and signal handling; its exceptions by meaning
    (module docstring)."""
    try:
        with strict_argparse(), signals_as_interrupts():
            return int(call() or 0)
    except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM/SIGHUP (Terminated)
        return _interrupted(e)
    except BrokenPipeError:
        raise
    except ConfigError as e:
        return _error(_one_line(e))
    except OSError as e:  # a file the user named: missing, unreadable, full disk
        where = f"{e.filename}: " if getattr(e, "filename", None) and str(e.filename) not in str(e) else ""
        return _error(f"{where}{e.strerror or _one_line(e)}" if where else _one_line(e))
    except MemoryError:
        return _error("out of memory; the run is larger than this machine holds (see the cost limits in the "
                      "README, --resolution, --hdx)")
    except Exception as e:  # noqa: BLE001 - classified below
        frame = _user_code_frame(e)
        if frame is not None:  # an error in the user's case file: name it, file and line
            return _error(f"{frame[0]}, line {frame[1]}: {type(e).__name__}: {_one_line(e)}")
        if isinstance(e, ValueError) and _explicit_raise_in_package(e):
            return _error(_one_line(e))
        import traceback

        traceback.print_exc()
        print(f"sphverify: internal error ({type(e).__name__}); this is a bug in sphverify: please report it "
              f"with the command line and the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
