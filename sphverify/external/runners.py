"""Studies whose runs another code makes: ``runner = "pysph"`` in a study file
(docs/external_codes.md). The study's options are the runner's (PySPH's scheme names, its
resolution, the case's parameters), checked when the study is read; each run is the code's
example, converted and scored, written where a run of ours would be, so that ``sweep``,
``convergence``, ``check``, ``verdicts`` and ``report`` read it as one of ours."""
from __future__ import annotations

import copy
from dataclasses import dataclass

from sphverify.config import ConfigError

RUNNERS = ("pysph",)


def runner_case(runner: str, case, source: str = "study"):
    """``case`` with the options of ``runner`` as its parameters (what a study's tables are
    checked against) and ``runner`` set."""
    if runner not in RUNNERS:
        raise ConfigError(f"{source}: runner: {runner!r} is not known; known: {', '.join(RUNNERS)} (leave it out "
                          "for sphverify's own solver)")
    from sphverify.external.pysph import runner_parameters

    proxy = copy.deepcopy(case)
    proxy.base_parameters = tuple(case.parameters)
    try:
        proxy.parameters = runner_parameters(case)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None
    proxy.runner = runner
    return proxy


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
    from sphverify.external.pysph import external_config

    return ExternalRunConfig(case.name, external_config(case, options))


def execute(task: dict):
    """One run of a runner study (the sweep's executors call this for tasks with a runner)."""
    from sphverify.external.pysph import execute_external

    return execute_external(task)
