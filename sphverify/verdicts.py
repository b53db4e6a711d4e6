"""The verdict table: every claim the toolkit checks, with what was expected, what the data
show, a computed verdict and where it comes from.

Rows come from the datasets only (nothing here is fixed prose):

- each refinement path of each study with a ``[convergence]`` table: the observed order and its
  PASS / FAIL / INCONCLUSIVE verdict (``sphverify.convergence``);
- each case expectation (``Case.expectations``: a metric's exact or theoretical value and the
  band a converged run must fall in) on the finest ok run of each line of each study;
- each CI threshold of origin ``theory`` or ``order`` on every study folder, and one row that
  sums up the ``regression`` thresholds (``sphverify.check``);
- each lecture claim of the operator-consistency study (``sphverify.consistency.claim_rows``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

PASS, FAIL, INCONCLUSIVE = "PASS", "FAIL", "INCONCLUSIVE"
VERDICTS = (PASS, FAIL, INCONCLUSIVE)


@dataclass(frozen=True)
class Expectation:
    """What theory (or the lecture) says a case's metric tends to: ``low <= value <= high`` on
    the finest ok run of every line (runs equal but for the resolution) that matches ``where``.
    ``statement`` is the claim in words, ``source`` its reference."""

    metric: str
    low: float
    high: float
    statement: str
    source: str
    where: tuple = ()  # ((option, value), ...)
    min_t_end: float = 0.0  # shorter runs are INCONCLUSIVE (too little signal for the metric)


@dataclass
class VerdictRow:
    claim: str
    expected: str
    observed: str
    verdict: str
    source: str

    def as_list(self):
        return [self.claim, self.expected, self.observed, self.verdict, self.source]


COLUMNS = ["claim", "expected", "observed", "verdict", "source"]


def _g(v, digits=3) -> str:
    if isinstance(v, (int, float)) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return "nan" if not (isinstance(v, (int, float)) and math.isfinite(v)) else f"{v:.{digits}g}"


# --------------------------------------------------------------------------------------------
# Studies


def convergence_rows(combined, study_name: str, folder: Path) -> list[VerdictRow]:
    """One row per refinement path of a study with a ``[convergence]`` table."""
    from sphverify.convergence import convergence_from_study

    table = convergence_from_study(combined)
    if table is None:
        return []
    case = combined.attrs.get("case", "?")
    rows = []
    for r in table.to_dict("records"):
        expected = ("no expected order declared" if not math.isfinite(r["expected_order"]) else
                    f"order >= {_g(r['min_order'])} (theory {_g(r['expected_order'])}"
                    + (f": {r['source']}" if r["source"] else "") + ")")
        used = ", ".join(str(u) for u in r["used"]) or "none"
        rows.append(VerdictRow(
            claim=f"{case}: {r['metric']} converges along {r['path']} ({r['path_definition']})",
            expected=expected,
            observed=f"order {_g(r['order'])} over resolutions {used}; {r['reason']}",
            verdict=r["verdict"],
            source=f"study {study_name}: sphverify convergence {folder / 'combined.nc'}"))
    return rows


def _runs(combined):
    """Per ok run: its flat configuration and its scalar values (from ``combined.nc``)."""
    from sphverify.check import runs_from_combined

    return [r for r in runs_from_combined(combined) if r.status == "ok"]


def _matches(config: dict, where) -> bool:
    for k, v in where:
        have = config.get(k)
        if isinstance(v, float) and isinstance(have, (int, float)):
            if not math.isclose(float(have), v, rel_tol=1e-9):
                return False
        elif str(have) != str(v):
            return False
    return True


def expectation_rows(combined, case, study_name: str) -> list[VerdictRow]:
    """One row per (expectation, line): the value at the finest ok run of the line."""
    from sphverify.check import lines_of, metric_value

    runs = _runs(combined)
    rows = []
    for e in getattr(case, "expectations", ()):
        matched = [r for r in runs if _matches(r.config, e.where) and metric_value(r, e.metric) is not None]
        # along an h/dx-law path, h/dx changes with the resolution within one line
        paths = json.loads(combined.attrs.get("convergence") or "{}").get("paths") or []
        lines = lines_of(matched, "resolution", varying=("hdx",) if any("hdx_law" in p for p in paths) else ())
        for line in lines:
            finest = max(line, key=lambda r: float(r.config.get("resolution", 0)))
            value = metric_value(finest, e.metric)
            # the options that tell this line from the others (e.g. shifting=none)
            differing = sorted(k for k in finest.config if k not in ("resolution", "threads", "seed") and
                               len({json.dumps(ln[0].config.get(k), default=str) for ln in lines}) > 1)
            label = ", ".join([f"{k}={v}" for k, v in e.where] + [f"{k}={finest.config[k]}" for k in differing])
            t_end = float(finest.config.get("t_end") or math.inf)
            if t_end < e.min_t_end:
                verdict, observed = INCONCLUSIVE, (f"{_g(value, 4)}, but t_end = {_g(t_end)} < {_g(e.min_t_end)}: too "
                                                   "short a run for this metric")
            elif value is None or not math.isfinite(value):
                verdict, observed = INCONCLUSIVE, "no finite value"
            else:
                verdict = PASS if e.low <= value <= e.high else FAIL
                trend = ""
                if len(line) >= 2:
                    res = sorted(line, key=lambda r: float(r.config.get("resolution", 0)))
                    vals = [metric_value(r, e.metric) for r in res]
                    trend = " (resolutions " + ", ".join(f"{int(float(r.config['resolution']))}: {_g(v, 4)}"
                                                         for r, v in zip(res, vals)) + ")"
                observed = f"{_g(value, 4)} at resolution {int(float(finest.config['resolution']))}{trend}"
            rows.append(VerdictRow(
                claim=f"{case.name}: {e.statement}" + (f" [{label}]" if label else ""),
                expected=f"{e.metric} in [{_g(e.low, 4)}, {_g(e.high, 4)}]",
                observed=observed, verdict=verdict,
                source=f"study {study_name} ({e.source})"))
    return rows


def study_rows(folder: Path) -> list[VerdictRow]:
    """Convergence and expectation rows of one study folder (empty without combined.nc)."""
    from sphverify.cases import load_case
    from sphverify.integrity import read_combined

    path = Path(folder) / "combined.nc"
    if not path.is_file():
        return []
    combined = read_combined(path)  # refused when edited, damaged or stale
    name = combined.attrs.get("study", Path(folder).name)
    rows = convergence_rows(combined, name, Path(folder))
    try:
        case = load_case(combined.attrs.get("case_spec") or combined.attrs.get("case", ""))
    except ValueError:
        return rows
    return rows + expectation_rows(combined, case, name)


# --------------------------------------------------------------------------------------------
# Thresholds and the consistency study


def threshold_verdict_rows(rows: list[dict], path) -> list[VerdictRow]:
    """Rows of ``theory`` and ``order`` thresholds, one summary row of the ``regression`` ones."""
    out = []
    regression = [r for r in rows if r.get("origin") == "regression"]
    for r in rows:
        if r.get("origin") not in ("theory", "order"):
            continue
        verdict = {"PASS": PASS, "INCONCLUSIVE": INCONCLUSIVE, "NO MATCH": INCONCLUSIVE}.get(r["result"], FAIL)
        value = r["value"]
        out.append(VerdictRow(
            claim=f"{r['case']}: {r['metric']} [{r['where']}] ({r['origin']} threshold #{r['threshold']})",
            expected=f"{r['bound']}" + (f"; {r['note']}" if r.get("note") else ""),
            observed=(f"{_g(value, 4)} ({r['run']})" if isinstance(value, float) and math.isfinite(value)
                      else r.get("detail") or r["result"]),
            verdict=verdict, source=f"sphverify check {r.get('study', '-')} --thresholds {path}"))
    if regression:
        n_pass = sum(r["result"] == "PASS" for r in regression)
        n_none = sum(r["result"] == "NO MATCH" for r in regression)
        n_fail = len(regression) - n_pass - n_none
        out.append(VerdictRow(
            claim=f"CI regression thresholds of {Path(str(path)).name} (measured values x a factor)",
            expected="every row passes (guards against change; certifies nothing)",
            observed=f"{n_pass} passed, {n_fail} failed, {n_none} without a matching run in this folder",
            verdict=FAIL if n_fail else (INCONCLUSIVE if n_none else PASS),
            source=f"sphverify check --thresholds {path}"))
    return out


def consistency_verdict_rows(path: Path) -> list[VerdictRow]:
    """The lecture's operator-consistency claims, verdicts computed from the dataset."""
    from sphverify.consistency import claim_rows
    from sphverify.integrity import read_consistency

    ds = read_consistency(path)  # refused when truncated, edited or empty
    rows = []
    try:
        claims = claim_rows(ds)
    except (KeyError, ValueError, IndexError) as e:  # a dataset without the study's variables
        return [VerdictRow(claim="operator-consistency claims", expected="the study's dataset",
                           observed=f"not computable from {path}: {type(e).__name__}: {e}"[:300],
                           verdict=INCONCLUSIVE, source=f"sphverify consistency ({path})")]
    for r in claims:
        rows.append(VerdictRow(
            claim=f"consistency {r['claim']} ({r['topic']}): {r['quantity']}",
            expected=str(r["expected"]),
            observed=str(r["observed"]) + (f"; {r['detail']}" if r["detail"] else ""),
            verdict=r["verdict"], source=f"sphverify consistency ({path})"))
    return rows


def verdict_counts(rows: list[VerdictRow]) -> dict:
    return {v: sum(r.verdict == v for r in rows) for v in VERDICTS}


def all_rows(study_dirs, threshold_rows_by_file: dict, consistency: Path | None) -> list[VerdictRow]:
    """Every verdict row of a reports folder (studies, thresholds files, consistency)."""
    rows = []
    for d in study_dirs:
        rows.extend(study_rows(d))
    for path, trows in threshold_rows_by_file.items():
        rows.extend(threshold_verdict_rows(trows, path))
    if consistency is not None:
        rows.extend(consistency_verdict_rows(consistency))
    return rows


