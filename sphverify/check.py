"""CI thresholds: ``sphverify check PATH --thresholds reference_data/thresholds.toml`` compares
run results with bounds and exits 1 on any failure or on a threshold that matches no run.

PATH is a sweep's output folder (its ``combined.nc``, or the files in ``runs/`` when there is
no combined dataset yet), a combined dataset, or one run's dataset.

Thresholds file::

    [[threshold]]
    case = "taylor-green"
    metric = "velocity_error_l1"     # a scalar of the runs or a time series (its final value)
    max = 0.05                       # and/or min = ...; at least one
    where = { scheme = "5", resolution = 64 }   # optional; matched against each run's config
    origin = "regression"            # required: where the bound comes from (below)
    claim = "ci.taylor-green"        # the id of the claim it guards (sphverify.claims)
    note = "measured 0.031 on 2026-12-13; bound = 1.5x"
    statistic = "final"              # optional: "final" (default, one value per run) or
                                     # "observed_order" (one value per line of the matched runs)
    against = "resolution"           # with observed_order: the parameter of the fit
    varying = ["hdx"]                # with observed_order: options that may change along the
                                     # line (a path hdx = c resolution^eps); default none

Origins: ``theory`` (the exact value of the metric and a bound from the discretisation error
theory predicts), ``order`` (``statistic = "observed_order"``: the observed order along a
refinement path is at least ``min``) or ``regression`` (a measured value times a factor: it
guards against change, it does not certify correctness). ``check`` and the report print each
row's origin.

Metric names are those of ``sphverify.sweep.run_scalars``: ``final_<series>`` (or the series
name itself), the case's summaries (``decay_rate_ratio``), ``energy_residual_max``,
``wall_time_s``, ``run_time_s``, ``n_particles``, ``n_steps``. ``where`` values are converted to the option's
type (so ``scheme = 5`` and ``scheme = "5"`` are the same, ``hdx = 2`` matches 2.0) and compared
with the run's resolved configuration; floats to 1e-9 relative. A matched run whose status is
not "ok" fails. An ``observed_order`` threshold groups the matched ok runs into lines (runs
equal in every option except ``against`` and threads) and checks the order that
``sphverify.convergence.observed_order`` fits to each (asymptotic range detected).

Margin: ``(max - value) / |max|`` or ``(value - min) / |min|`` (the smaller with both);
negative means failed.

Results: PASS, FAIL, INCONCLUSIVE (an order threshold whose fit has no verdict: fewer than three
points, a resolution span under 2x or an error that does not fall, see
``sphverify.convergence.fit_verdict``), NO MATCH (no run matches: fails) or SKIP (no match with
``--allow-unmatched``). Only PASS counts as passed; the exit code is 0 only when every row
passed or was skipped on request.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package
    import tomli as tomllib

import numpy as np

from sphverify.config import ConfigError

CLI_NAME = "check"

THRESHOLD_KEYS = ("case", "metric", "max", "min", "where", "note", "statistic", "against", "origin", "varying",
                  "claim")
STATISTICS = ("final", "observed_order")
# run scalars that are measured costs, not quantities a theory predicts (no origin = "theory")
MEASURED_COSTS = ("wall_time_s", "run_time_s", "n_steps", "n_particles")
ORIGINS = ("theory", "order", "regression")
def _default_thresholds() -> Path:
    from sphverify.references import reference_file

    return reference_file("thresholds.toml")


DEFAULT_THRESHOLDS = _default_thresholds()
FLOAT_MATCH_RTOL = 1e-9
IGNORED_FOR_LINES = ("threads",)


@dataclass(frozen=True)
class Threshold:
    """One validated ``[[threshold]]`` entry; ``where`` values typed as the options."""

    index: int
    case: str
    metric: str
    max: float | None = None
    min: float | None = None
    where: dict = field(default_factory=dict)
    note: str = ""
    statistic: str = "final"
    against: str = "resolution"
    origin: str = "regression"
    varying: tuple = ()
    claim: str = ""  # the id of the claim it guards (sphverify.claims)

    @property
    def label(self) -> str:
        return f"threshold #{self.index} ({self.case} {self.metric})"


# the run record and its readers live in the results layer (sphverify.results)
from sphverify.results import RunRecord, flat_config, run_from_dataset, runs_from_combined  # noqa: E402,F401


# --------------------------------------------------------------------------------------------
# Thresholds file


def load_thresholds(path) -> list[Threshold]:
    """Read and validate a thresholds file; ConfigError naming the entry for unknown keys, a
    missing metric or case, neither max nor min, or a ``where`` key the case does not have."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"thresholds: file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path.name}: not valid TOML ({e})") from None
    extra = sorted(set(data) - {"threshold"})
    if extra:
        raise ConfigError(f"{path.name}: unknown key(s) {', '.join(extra)}; entries go in [[threshold]] tables")
    entries = data.get("threshold", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path.name}: no [[threshold]] entries")
    return [parse_threshold(entry, i + 1, path.name) for i, entry in enumerate(entries)]


def parse_threshold(entry: dict, index: int, source: str = "thresholds") -> Threshold:
    """One entry of the file, validated (see load_thresholds)."""
    from sphverify.cases import load_case
    from sphverify.sweep import check_option_value, option_names

    name = f"{source}: threshold #{index}"
    if not isinstance(entry, dict):
        raise ConfigError(f"{name}: expected a table")
    if isinstance(entry.get("case"), str) and isinstance(entry.get("metric"), str):
        name += f" ({entry['case']} {entry['metric']})"
    unknown = sorted(set(entry) - set(THRESHOLD_KEYS))
    if unknown:
        raise ConfigError(f"{name}: unknown key(s) {', '.join(unknown)}; known: {', '.join(THRESHOLD_KEYS)}")
    for key in ("case", "metric"):
        if not isinstance(entry.get(key), str) or not entry[key]:
            raise ConfigError(f"{name}: {key}: required, a non-empty string")
    bounds = {}
    for key in ("max", "min"):
        if key in entry:
            v = entry[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{name}: {key}: expected a finite number, got {v!r}")
            bounds[key] = float(v)
    if not bounds:
        raise ConfigError(f"{name}: needs max or min (or both)")
    if len(bounds) == 2 and not bounds["min"] < bounds["max"]:
        raise ConfigError(f"{name}: min {bounds['min']:g} must be below max {bounds['max']:g}")
    statistic = entry.get("statistic", "final")
    if statistic not in STATISTICS:
        raise ConfigError(f"{name}: statistic: {statistic!r} is not one of {', '.join(STATISTICS)}")
    note = entry.get("note", "")
    if not isinstance(note, str):
        raise ConfigError(f"{name}: note: expected a string")
    try:
        case = load_case(entry["case"])
    except ConfigError as e:
        raise ConfigError(f"{name}: {e}") from None
    where = entry.get("where", {})
    if not isinstance(where, dict):
        raise ConfigError(f"{name}: where: expected a table, e.g. where = {{ resolution = 64 }}")
    typed_where = {k: check_option_value(case, k, v, f"{name}: where") for k, v in where.items()}
    against = entry.get("against", "resolution")
    if "against" in entry and statistic != "observed_order":
        raise ConfigError(f"{name}: against: only with statistic = \"observed_order\"")
    if against not in option_names(case):
        raise ConfigError(f"{name}: against: unknown option {against!r}")
    origin = entry.get("origin")
    if origin not in ORIGINS:
        raise ConfigError(f"{name}: origin: required, one of {', '.join(ORIGINS)} (where the bound comes from), "
                          f"got {origin!r}")
    if (origin == "order") != (statistic == "observed_order"):
        raise ConfigError(f"{name}: origin = \"order\" goes with statistic = \"observed_order\" and only with it")
    if statistic == "observed_order" and "min" not in bounds:
        raise ConfigError(f"{name}: min: required for an order threshold (the lowest acceptable observed order)")
    if origin == "theory" and entry["metric"] in MEASURED_COSTS:
        raise ConfigError(f"{name}: origin: \"theory\" needs a metric theory gives a value for; {entry['metric']} is a "
                          "measured cost (use origin = \"regression\")")
    varying = entry.get("varying", [])
    if not isinstance(varying, list) or not all(isinstance(v, str) for v in varying):
        raise ConfigError(f"{name}: varying: expected a list of option names, e.g. [\"hdx\"]")
    if varying and statistic != "observed_order":
        raise ConfigError(f"{name}: varying: only with statistic = \"observed_order\"")
    for v in varying:
        if v not in option_names(case):
            raise ConfigError(f"{name}: varying: unknown option {v!r}")
    claim_id = entry.get("claim", "")
    if claim_id:
        from sphverify.claims import CLAIMS

        if not isinstance(claim_id, str) or claim_id not in CLAIMS:
            raise ConfigError(f"{name}: claim: {claim_id!r} is not a claim of sphverify.claims; known: "
                              + ", ".join(sorted(CLAIMS)))
    return Threshold(index=index, case=case.name, metric=entry["metric"], where=typed_where, note=note,
                     statistic=statistic, against=against, origin=origin, varying=tuple(varying), claim=claim_id,
                     **bounds)


# --------------------------------------------------------------------------------------------
# Runs to check


def load_runs(path) -> list[RunRecord]:
    """The runs under ``path``: a sweep folder, a combined dataset or a run dataset."""
    from sphverify.io import read_dataset

    path = Path(path)
    if path.is_dir():
        if (path / "combined.nc").is_file():
            return runs_from_combined(_read_combined(path / "combined.nc"))
        files = sorted((path / "runs").glob("*.nc")) or sorted(path.glob("*.nc"))
        if not files:
            raise ConfigError(f"PATH: {path} holds no combined.nc and no run files")
        return [run_from_dataset(_read_run(f), f.stem) for f in files]
    if not path.exists():
        raise ConfigError(f"PATH: {str(path)!r} does not exist")
    ds = read_dataset(path)
    if "status" in ds.data_vars and "config" in ds.data_vars:
        return runs_from_combined(_read_combined(path, ds))
    return [run_from_dataset(_read_run(path, ds), path.stem)]


def _read_run(path, ds=None):
    """A run dataset, refused in one line when it is not one of sphverify's."""
    from sphverify.io import read_dataset

    ds = read_dataset(path) if ds is None else ds
    if not ds.attrs.get("config") or "status" not in ds.attrs:
        raise ConfigError(f"PATH: {path} is not a sphverify run or study dataset (no run configuration and status)")
    return ds


def _read_combined(path, ds=None):
    """A study's combined dataset, refused when it is not the combination of the run files
    beside it (changed, missing or newer run files, a hand-edited or damaged combination:
    ``sphverify.integrity.read_combined``)."""
    from sphverify.integrity import read_combined

    try:
        return read_combined(path)
    except ConfigError as e:
        raise ConfigError(f"PATH: {e}") from None


# --------------------------------------------------------------------------------------------
# Evaluation


def matches(threshold: Threshold, run: RunRecord) -> bool:
    """The run is of the threshold's case and its config equals every ``where`` value."""
    if run.case != threshold.case:
        return False
    for key, wanted in threshold.where.items():
        if key not in run.config:
            return False
        have = run.config[key]
        if isinstance(wanted, float) and isinstance(have, (int, float)):
            if not math.isclose(float(have), wanted, rel_tol=FLOAT_MATCH_RTOL):
                return False
        elif str(have) != str(wanted):
            return False
    return True


def metric_value(run: RunRecord, metric: str) -> float | None:
    """The run's value of ``metric`` (a scalar, or ``final_<metric>``); None if absent."""
    for name in (metric, f"final_{metric}"):
        if name in run.scalars:
            return run.scalars[name]
    return None


def _or_nan(value):
    return math.nan if value is None else value


def margin(threshold: Threshold, value: float) -> float:
    """Relative distance to the nearest bound, positive inside (module docstring)."""
    margins = []
    if threshold.max is not None:
        margins.append((threshold.max - value) / abs(threshold.max) if threshold.max else -value)
    if threshold.min is not None:
        margins.append((value - threshold.min) / abs(threshold.min) if threshold.min else value)
    return min(margins)


def _row(threshold, run_label, value, result, detail=""):
    bound = " ".join(f"{k} {v:.4g}" for k, v in (("min", threshold.min), ("max", threshold.max)) if v is not None)
    metric = threshold.metric if threshold.statistic == "final" else \
        f"order({threshold.metric} vs {threshold.against})"
    where = ", ".join(f"{k}={v}" for k, v in threshold.where.items()) or "*"
    ok_value = value is not None and math.isfinite(value)
    return {"threshold": threshold.index, "origin": threshold.origin, "claim": threshold.claim, "metric": metric,
            "where": where, "run": run_label,
            "value": value if ok_value else math.nan, "bound": bound,
            "margin": margin(threshold, value) if ok_value else math.nan, "result": result, "detail": detail}


def _judge(threshold, value):
    if value is None or not math.isfinite(value):
        return "FAIL", "value is not finite"
    return ("PASS", "") if margin(threshold, value) >= 0 else ("FAIL", "out of bounds")


def evaluate_final(threshold: Threshold, runs: list[RunRecord]) -> list[dict]:
    """One row per matched run: its value of the metric against the bounds."""
    rows = []
    for run in runs:
        value = metric_value(run, threshold.metric)
        if run.status != "ok":
            rows.append(_row(threshold, run.label, value, "FAIL", f"run status {run.status}: {run.error}"[:200]))
        elif value is None:
            rows.append(_row(threshold, run.label, None, "FAIL",
                             f"no metric {threshold.metric!r}; has {', '.join(sorted(run.scalars))}"))
        else:
            rows.append(_row(threshold, run.label, value, *_judge(threshold, value)))
    return rows


def lines_of(runs: list[RunRecord], against: str, varying=()) -> list[list[RunRecord]]:
    """Runs grouped into lines: equal configuration except ``against``, the ``varying``
    options and threads."""
    groups = {}
    for run in runs:
        key = json.dumps({k: v for k, v in run.config.items() if k not in (against, *varying, *IGNORED_FOR_LINES)},
                         sort_keys=True, default=str)
        groups.setdefault(key, []).append(run)
    return list(groups.values())


def evaluate_order(threshold: Threshold, runs: list[RunRecord]) -> list[dict]:
    """One row per line of the matched runs: the observed order of the metric."""
    from sphverify.convergence import INCONCLUSIVE, fit_verdict, observed_order, spacing

    rows = []
    bad = [r for r in runs if r.status != "ok"]
    for run in bad:
        rows.append(_row(threshold, run.label, None, "FAIL", f"run status {run.status}: {run.error}"[:200]))
    for line in lines_of([r for r in runs if r.status == "ok"], threshold.against, threshold.varying):
        values = np.array([float(r.config[threshold.against]) for r in line])
        errors = np.array([_or_nan(metric_value(r, threshold.metric)) for r in line])
        label = f"{threshold.against}=" + ",".join(f"{v:g}" for v in sorted(values))
        if len(line) < 2:
            rows.append(_row(threshold, label, None, "FAIL", "a line needs at least 2 runs"))
            continue
        fit = observed_order(spacing(threshold.against, values), errors, range_values=values)
        used = ",".join(f"{v:g}" for v in fit.values[fit.used])
        verdict, why = fit_verdict(fit, min_order=threshold.min if threshold.min is not None else -math.inf)
        if verdict == INCONCLUSIVE:
            rows.append(_row(threshold, label, fit.order, INCONCLUSIVE, f"fit over {threshold.against}={used}; {why}"))
            continue
        result, detail = _judge(threshold, fit.order)
        rows.append(_row(threshold, label, fit.order, result, f"fit over {threshold.against}={used}; {detail}".rstrip("; ")))
    return rows


def evaluate(thresholds: list[Threshold], runs: list[RunRecord], allow_unmatched: bool = False):
    """A pandas DataFrame with one row per (threshold, matched run or line); a threshold that
    matches no run gives one row with result "NO MATCH" (or "SKIP" with ``allow_unmatched``)."""
    import pandas as pd

    rows = []
    for threshold in thresholds:
        matched = [r for r in runs if matches(threshold, r)]
        if not matched:
            rows.append(_row(threshold, "-", None, "SKIP" if allow_unmatched else "NO MATCH", "no run matches"))
        elif threshold.statistic == "observed_order":
            rows.extend(evaluate_order(threshold, matched))
        else:
            rows.extend(evaluate_final(threshold, matched))
    return pd.DataFrame(rows)


def format_table(table) -> str:
    """The result table as aligned text (origin, the claim it guards, metric, where, run, value,
    bound, margin, result)."""
    header = ["#", "origin", "claim", "metric", "where", "run", "value", "bound", "margin", "result"]
    lines = [[str(r.threshold), r.origin, getattr(r, "claim", "") or "-", r.metric, r.where, r.run,
              "-" if math.isnan(r.value) else f"{r.value:.5g}",
              r.bound, "-" if math.isnan(r.margin) else f"{100 * r.margin:+.1f}%",
              r.result + (f" ({r.detail})" if r.detail and r.result != "PASS" else "")]
             for r in table.itertuples()]
    widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
    fmt = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    return "\n".join([fmt(header), fmt(["-" * w for w in widths])] + [fmt(line) for line in lines])


def failed(table) -> bool:
    """True unless every row passed or was skipped on request (``--allow-unmatched``)."""
    return bool((~table["result"].isin(["PASS", "SKIP"])).any())


def result_counts(table) -> dict:
    """Rows per outcome: passed, failed (FAIL and NO MATCH), inconclusive, skipped."""
    r = table["result"]
    return {"passed": int((r == "PASS").sum()), "failed": int(r.isin(["FAIL", "NO MATCH"]).sum()),
            "inconclusive": int((r == "INCONCLUSIVE").sum()), "skipped": int((r == "SKIP").sum())}


def format_counts(counts: dict) -> str:
    text = f"{counts['passed']} passed, {counts['failed']} failed, {counts['inconclusive']} inconclusive"
    if counts["skipped"]:
        text += f", {counts['skipped']} skipped (not passed: no run matched)"
    return text


def cli_main(argv: list[str]) -> int:
    """``sphverify check PATH [--thresholds FILE] [--allow-unmatched]``: exit 0 when every
    threshold passes, 1 otherwise."""
    p = argparse.ArgumentParser(prog="sphverify check", allow_abbrev=False, description="Check run results against CI thresholds.")
    p.add_argument("path", help="a sweep output folder, a combined dataset or a run dataset")
    p.add_argument("--thresholds", default=str(DEFAULT_THRESHOLDS),
                   help=f"thresholds file (default: {DEFAULT_THRESHOLDS}, the shipped thresholds.toml)")
    p.add_argument("--allow-unmatched", action="store_true",
                   help="a threshold matching no run is skipped instead of failing")
    args = p.parse_args(argv)
    thresholds = load_thresholds(args.thresholds)  # validated before reading any data
    runs = load_runs(args.path)
    table = evaluate(thresholds, runs, allow_unmatched=args.allow_unmatched)
    if args.allow_unmatched and (table["result"] == "SKIP").all():
        raise ConfigError(f"--allow-unmatched: no threshold of {args.thresholds} matches a run in {args.path}; "
                          "nothing was checked")
    print(format_table(table))
    print(f"\n{format_counts(result_counts(table))}")
    return 1 if failed(table) else 0


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
