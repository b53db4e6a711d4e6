"""Studies whose runs another code makes (docs/external_codes.md), written where a run of ours
would be, so that ``sweep``, ``convergence``, ``check``, ``verdicts`` and ``report`` read them as
ours:

* ``runner = "pysph"``: PySPH's own example at each point (PySPH's scheme names, its
  resolution, the case's parameters), converted and scored;
* ``runner = "files"``: particle files a code already wrote, one per point: the option
  ``input`` names the file or folder (relative to the study file), the others (``scheme``,
  ``resolution``, the case's parameters, ...) say where it sits and must agree with what the
  file itself says; each is scored by ``sphverify.external.score``.

The options are checked when the study is read."""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from sphverify.cases import load_case
from sphverify.config import RUN_OPTION_BY_NAME, ConfigError, Option
from sphverify.external.pysph import execute_external, external_config, runner_parameters
from sphverify.external.readers import read_input
from sphverify.external.score import SCOREABLE, file_sha1, score

RUNNERS = ("pysph", "files")


def files_parameters(case) -> tuple:
    """The options of a ``runner = "files"`` study of ``case``."""
    if case.name not in SCOREABLE and not getattr(case, "source_file", None):
        raise ConfigError(f"runner = \"files\": case {case.name} cannot be scored from particles; scoreable: "
                          f"{', '.join(SCOREABLE)}")
    res, hdx, t_end = (RUN_OPTION_BY_NAME[k] for k in ("resolution", "hdx", "t_end"))
    return (Option("input", None, str, "the particle file or folder of this run (relative to the study file)"),
            Option("scheme", None, str, "the scored code's scheme label"),
            Option("code_name", None, str, "the scored code (when the files do not say)"),
            Option("code_version", None, str, "its version (when the files do not say)"),
            Option("resolution", None, int, res.help, low=res.low, high=res.high),
            Option("hdx", None, float, hdx.help, low=hdx.low, high=hdx.high),
            Option("t_end", None, float, "judge the outputs up to this time", low=0.0, high=t_end.high, low_open=True),
            *(Option(o.name, None, o.type, o.help, o.choices, o.low, o.high, o.low_open)
              for o in getattr(case, "base_parameters", case.parameters)))


def runner_case(runner: str, case, source: str = "study", base_dir="."):
    """``case`` with the options of ``runner`` as its parameters (what a study's tables are
    checked against), ``runner`` and the study file's folder set."""
    from pathlib import Path

    if runner not in RUNNERS:
        raise ConfigError(f"{source}: runner: {runner!r} is not known; known: {', '.join(RUNNERS)} (leave it out "
                          "for sphverify's own solver)")
    proxy = copy.deepcopy(case)
    proxy.base_parameters = tuple(case.parameters)
    try:
        proxy.parameters = runner_parameters(case) if runner == "pysph" else files_parameters(proxy)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None
    proxy.runner = runner
    proxy.study_dir = str(Path(base_dir).resolve())
    return proxy


def files_config(case, options: dict) -> dict:
    """The resolved configuration of a ``runner = "files"`` run: its input (absolute, must
    exist) and its options as given."""
    from pathlib import Path

    params = {o.name: o for o in case.parameters}
    unknown = sorted(set(options) - set(params) - {"threads"})
    if unknown:
        raise ConfigError(f"unknown option(s) {', '.join(unknown)} for a run of files; known: {', '.join(sorted(params))}")
    for key, what in (("input", "its particle file or folder"), ("code_name", "the code that wrote it"),
                      ("scheme", "its scheme label"), ("resolution", "its resolution")):
        if options.get(key) is None:
            raise ConfigError(f"{key}: every run of a runner = \"files\" study names {what} (in [fixed], [sweep] "
                              "or [[combination]])")
    path = Path(str(options["input"]))
    path = path if path.is_absolute() else Path(getattr(case, "study_dir", ".")) / path
    if not path.exists():
        raise ConfigError(f"input: {str(path)!r} does not exist")
    values = {k: params[k].check(v) for k, v in options.items() if k != "threads" and v is not None}
    values["input"] = str(path)
    # the outputs it holds (what the combined dataset's time grid needs) and its content hash
    # (a changed file is a changed run)
    times = read_input(path, case=case).times
    t_end = values.get("t_end", float(times[-1]))
    values.update(t_end=float(t_end), n_outputs=max(1, int(np.sum(times <= t_end * (1 + 1e-9))) - 1),
                  input_sha1=file_sha1(path))
    base = {o.name for o in getattr(case, "base_parameters", ())}
    return {"case": case.name, "runner": "files", "code": values["code_name"],
            **{k: v for k, v in values.items() if k not in base},
            "case_params": {k: v for k, v in values.items() if k in base}}


@dataclass(frozen=True)
class ExternalRunConfig:
    """A planned run of another code: its resolved configuration (``resolved()``, what the run
    file records and a rerun compares)."""

    case: str
    resolved_dict: dict

    def resolved(self) -> dict:
        return dict(self.resolved_dict)

    def __getattr__(self, name):
        d = self.__dict__.get("resolved_dict", {})
        if name in d:
            return d[name]
        if name in d.get("case_params", {}):
            return d["case_params"][name]
        raise AttributeError(name)


def plan_config(case, options: dict) -> ExternalRunConfig:
    """The checked configuration of one run of a runner study."""
    if getattr(case, "runner", None) == "files":
        return ExternalRunConfig(case.name, files_config(case, options))
    return ExternalRunConfig(case.name, external_config(case, options))


def execute(task: dict):
    """One run of a runner study (the sweep's executors call this for tasks with a runner)."""
    if task.get("runner") == "files":
        return execute_files(task)
    return execute_external(task)


def execute_files(task: dict):
    """Score the input of one run of a ``runner = "files"`` study."""
    import json
    from pathlib import Path


    case = load_case(task["case"])
    proxy = runner_case("files", case, base_dir=task.get("study_dir", "."))
    resolved = files_config(proxy, task["options"])
    cli = {**{k: v for k, v in resolved.items() if k not in ("case", "runner", "input", "case_params")},
           **resolved["case_params"]}
    ds = score(read_input(Path(resolved["input"]), case=case), case, cli, input_path=resolved["input"])
    ds.attrs["scored_config"] = ds.attrs["config"]
    ds.attrs["config"] = json.dumps(resolved, sort_keys=True)  # the planned configuration: what a rerun compares
    return ds
