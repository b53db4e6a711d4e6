"""The verdict table: every claim the toolkit checks, with what was expected, what the data
show, a computed verdict and where the claim comes from. One set of verdict objects
(``all_rows``) feeds page 1 of the report, its study pages, ``sphverify convergence`` and
``sphverify check``: each reads the same functions on the same datasets, so they cannot
disagree (tests/test_claims_pages.py compares them).

Every row names an entry of the claims registry (``sphverify.claims``): its statement, source
and tolerance come from there, and its group (lecture claims, toolkit expectations,
regression guards) too. Rows come from the datasets only:

- each refinement path of each study with a ``[convergence]`` table: the observed order and
  its verdict (``sphverify.convergence.convergence_from_study``; a path may name its own claim,
  e.g. "at fixed h/dx the error stalls at a floor");
- each case expectation (``Case.expectations``): the distance of a metric from its exact value
  along each path of the study, judged as a convergence claim (observed order); a line with
  fewer than three resolutions gives no order, only a regression guard (a band at one
  resolution), labelled so;
- each CI threshold (``sphverify.check``) on every study folder: a regression guard listed
  under its claim; a threshold that matches no run of the folder is "NOT RUN" (not counted);
- each claim of the operator-consistency study (``sphverify.consistency.claim_rows``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

from sphverify.claims import Expectation  # noqa: F401  (a case's claim on a metric; the cases declare them)

PASS, FAIL, INCONCLUSIVE = "PASS", "FAIL", "INCONCLUSIVE"
NOT_RUN = "NOT RUN"  # a guard without a matching run in this folder: listed, never counted
VERDICTS = (PASS, FAIL, INCONCLUSIVE)


@dataclass
class VerdictRow:
    claim: str  # the statement, with the instance (path, line, dataset) it was judged on
    expected: str
    observed: str
    verdict: str
    source: str
    claim_id: str = ""
    group: str = ""
    where: str = ""  # the dataset it was computed from (study, thresholds file)
    guards: str = ""  # for a regression guard: the id of the claim it guards
    key: str = ""  # unique per instance, for comparing pages
    guard_rows: list = field(default_factory=list)  # the regression guards listed under this row

    def as_list(self):
        return [self.claim, self.expected, self.observed, self.verdict, self.source]


COLUMNS = ["claim", "expected", "observed", "verdict", "source"]


def _g(v, digits=3) -> str:
    if isinstance(v, (int, float)) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return "nan" if not (isinstance(v, (int, float)) and math.isfinite(v)) else f"{v:.{digits}g}"


def _entry(claim_id):
    from sphverify.claims import claim

    return claim(claim_id)


# --------------------------------------------------------------------------------------------
# Studies


def convergence_rows(combined, study_name: str, folder: Path) -> list[VerdictRow]:
    """One row per refinement path of a study with a ``[convergence]`` table (the same table
    ``sphverify convergence`` prints)."""
    from sphverify.convergence import convergence_from_study

    table = convergence_from_study(combined)
    if table is None:
        return []
    case = combined.attrs.get("case", "?")
    rows = []
    for r in table.to_dict("records"):
        cid = r.get("claim") or ""
        entry = _entry(cid) if cid else None
        kind = r.get("claim_kind", "order")
        if kind == "floor":
            expected = f"stalls: finest local order < {_g(entry.floor_fraction)} x {_g(r['expected_order'])}"
        elif not math.isfinite(r["expected_order"]) and not math.isfinite(r["min_order"]):
            expected = "no expected order (diagnostic)"
        else:
            expected = f"order >= {_g(r['min_order'])} (theory {_g(r['expected_order'])})"
        used = ", ".join(str(u) for u in r["used"]) or "none"
        statement = entry.statement if entry is not None else f"{r['metric']} converges"
        rows.append(VerdictRow(
            claim=f"{case}: {statement} [{r['metric']}, path {r['path']}: {r['path_definition']}]",
            expected=expected,
            observed=(f"order {_g(r['order'])} over resolutions {used}"
                      + (f" (local orders {', '.join(_g(v, 2) for v in r['local_orders'])})" if kind != "floor" and
                         len(r["local_orders"]) > 1 else "") + f"; {r['reason']}"),
            verdict=r["verdict"], source=entry.source if entry is not None else (r.get("source") or ""),
            claim_id=cid, group=entry.group if entry is not None else "",
            where=f"study {study_name} ({folder / 'combined.nc'})",
            key=f"convergence:{study_name}:{r['metric']}:{r['path']}"))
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


def _expectation_lines(combined, runs):
    """(name, runs) per refinement path of the study (its declared paths, else one per line)."""
    from sphverify.check import lines_of
    from sphverify.convergence import study_paths

    settings = json.loads(combined.attrs.get("convergence") or "{}")
    if settings.get("paths"):
        out = []
        for path in study_paths(combined, "resolution"):
            on = [r for r in runs if path.contains(r.config)]
            if on:
                out.append((path.name, on))
        return out
    lines = lines_of(runs, "resolution")
    out = []
    for line in lines:
        ref = line[0].config
        differing = sorted(k for k in ref if k not in ("resolution", "threads", "seed") and
                           len({json.dumps(ln[0].config.get(k), default=str) for ln in lines}) > 1)
        out.append((", ".join(f"{k}={ref[k]}" for k in differing) or "all runs", line))
    return out


def expectation_rows(combined, case, study_name: str) -> list[VerdictRow]:
    """One row per (expectation, path of the study): the distance of the metric from its exact
    value along the path, as a convergence claim (``sphverify.convergence``); with fewer than
    three resolutions a regression guard (the claim's band at the finest run)."""
    from sphverify.check import metric_value
    from sphverify.convergence import fit_verdict, observed_order

    runs = _runs(combined)
    rows = []
    for e in getattr(case, "expectations", ()):
        entry = _entry(e.claim)
        matched = [r for r in runs if _matches(r.config, e.where) and metric_value(r, e.metric) is not None]
        for name, line in _expectation_lines(combined, matched):
            if e.only_paths and name not in e.only_paths:
                continue
            line = sorted(line, key=lambda r: float(r.config.get("resolution", 0)))
            res = [float(r.config["resolution"]) for r in line]
            vals = [metric_value(r, e.metric) for r in line]
            finest = line[-1]
            label = ", ".join([f"{k}={v}" for k, v in e.where] + ([f"path {name}"] if name else []))
            trend = ", ".join(f"{int(x)}: {_g(v, 4)}" for x, v in zip(res, vals))
            t_end = float(finest.config.get("t_end") or math.inf)
            key = f"expectation:{study_name}:{e.claim}:{e.metric}:{name}"
            base = dict(source=entry.source, claim_id=e.claim, where=f"study {study_name}", key=key)
            statement = f"{case.name}: {entry.statement} [{e.metric}; {label}]"
            if t_end < e.min_t_end:
                rows.append(VerdictRow(claim=statement, expected=entry.expected,
                                       observed=f"t_end = {_g(t_end)} < {_g(e.min_t_end)}: too short a run for this "
                                                f"metric ({trend})", verdict=INCONCLUSIVE, group=entry.group, **base))
                continue
            distinct = sorted(set(res))
            if entry.kind == "order" and len(distinct) >= 3 and entry.exact is not None:
                dist = [abs(v - entry.exact) if v is not None and math.isfinite(v) else math.nan for v in vals]
                fit = observed_order([1.0 / x for x in res], dist, range_values=res,
                                     fit_range=(min(res), max(res)), expected_order=entry.expected_order)
                verdict, reason = fit_verdict(fit, entry.expected_order, entry.min_order,
                                              max_distance=entry.max_distance)
                rows.append(VerdictRow(
                    claim=statement,
                    expected=f"|{e.metric} - {_g(entry.exact)}| falls at order >= "
                             f"{_g(entry.min_order if entry.min_order is not None else entry.expected_order - 0.2)}",
                    observed=f"order {_g(fit.order)} (values {trend}); {reason}", verdict=verdict, group=entry.group,
                    **base))
                continue
            # one resolution (or a band claim): a regression guard, never a verification verdict
            low = entry.low if entry.low is not None else -math.inf
            high = entry.high if entry.high is not None else math.inf
            value = vals[-1]
            if entry.low is None and entry.high is None:
                verdict, observed = INCONCLUSIVE, (f"{trend}: fewer than three resolutions, no order and no band "
                                                   "declared")
            elif value is None or not math.isfinite(value):
                verdict, observed = INCONCLUSIVE, "no finite value"
            else:
                verdict = PASS if low <= value <= high else FAIL
                observed = f"{_g(value, 4)} at resolution {int(res[-1])} ({trend})"
            rows.append(VerdictRow(
                claim=f"regression guard of {e.claim}: {statement}",
                expected=f"{e.metric} in [{_g(low, 4)}, {_g(high, 4)}] ({entry.tolerance})",
                observed=observed, verdict=verdict, group="regression", guards=e.claim, **base))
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
    return rows + expectation_rows_with_spread(combined, case, name)


def expectation_rows_with_spread(combined, case, study_name: str) -> list[VerdictRow]:
    """``expectation_rows`` of the unperturbed runs; with a perturbation axis (``[perturbation]``
    of the study, e.g. a 1 % change of dt) each row is judged on every member too, and a PASS
    or FAIL that a member does not share becomes INCONCLUSIVE: the same rule as the convergence
    rows (``sphverify.convergence.convergence_with_spread``), so one claim gives one row."""
    from sphverify.convergence import perturbation_axis, perturbation_member

    axis = perturbation_axis(combined)
    if axis is None:
        return expectation_rows(combined, case, study_name)
    p = json.loads(combined.attrs["perturbation"])
    members = {v: {r.key: r for r in expectation_rows(perturbation_member(combined, v), case, study_name)}
               for v in p["values"]}
    out = []
    for row in members[p["nominal"]].values():
        verdicts = {v: (m[row.key].verdict if row.key in m else "missing") for v, m in members.items()}
        listed = ", ".join(f"{_g(v)}: {verdict}" for v, verdict in verdicts.items())
        if row.verdict in (PASS, FAIL) and any(v != row.verdict for v in verdicts.values()):
            row = replace(row, verdict=INCONCLUSIVE,
                          observed=f"{row.observed}; the verdict changes under the perturbation ({axis} {listed})")
        else:
            row = replace(row, observed=f"{row.observed}; the same verdict at every {axis} ({listed})")
        out.append(row)
    return out


# --------------------------------------------------------------------------------------------
# Thresholds and the consistency study


def threshold_verdict_rows(rows: list[dict], path) -> list[VerdictRow]:
    """One regression-guard row per threshold result (``sphverify.check.evaluate``, the rows
    ``sphverify check`` prints); a threshold that matched no run is NOT RUN (not counted).
    An ``order`` threshold (an observed order along a line) counts in its claim's group."""
    out = []
    for r in rows:
        cid = r.get("claim") or ""
        entry = _entry(cid) if cid else None
        result = r["result"]
        verdict = {"PASS": PASS, "INCONCLUSIVE": INCONCLUSIVE, "NO MATCH": NOT_RUN, "SKIP": NOT_RUN}.get(result, FAIL)
        value = r["value"]
        group = entry.group if (entry is not None and r.get("origin") == "order") else "regression"
        observed = (f"{_g(value, 4)} ({r['run']})" if isinstance(value, float) and math.isfinite(value)
                    else (r.get("detail") or result))
        if verdict == NOT_RUN:
            observed = "not run here: no run of this folder matches"
        out.append(VerdictRow(
            claim=f"{r['case']}: {r['metric']} [{r['where']}] (threshold #{r['threshold']}, origin {r['origin']}"
                  + (f"; {r.get('study', '-')} run {r['run']})" if r["run"] != "-" else ")"),
            expected=f"{r['bound']}" + (f"; {r['note']}" if r.get("note") else ""),
            observed=observed, verdict=verdict,
            source=(entry.source if entry is not None else "") + f"; sphverify check --thresholds {Path(str(path)).name}",
            claim_id=cid, group=group, guards=cid if group == "regression" else "",
            where=f"{r.get('study', '-')}", key=f"threshold:{Path(str(path)).name}:{r['threshold']}:{r.get('study')}:"
                                               f"{r['run']}"))
    return out


def consistency_verdict_rows(path: Path) -> list[VerdictRow]:
    """The operator-consistency claims, verdicts computed from the dataset."""
    from sphverify.consistency import claim_rows
    from sphverify.integrity import read_consistency

    ds = read_consistency(path)  # refused when truncated, edited or empty
    try:
        claims = claim_rows(ds)
    except (KeyError, ValueError, IndexError) as e:  # a dataset without the study's variables
        return [VerdictRow(claim="operator-consistency claims", expected="the study's dataset",
                           observed=f"not computable from {path}: {type(e).__name__}: {e}"[:300],
                           verdict=INCONCLUSIVE, source="sphverify consistency", claim_id="", group="toolkit",
                           where=str(path), key="consistency:unreadable")]
    rows = []
    seen = {}
    for r in claims:
        seen[r["id"]] = seen.get(r["id"], 0) + 1
        rows.append(VerdictRow(
            claim=f"{r['statement']} [{r['quantity']}]",
            expected=str(r["expected"]),
            observed=str(r["observed"]) + (f"; {r['detail']}" if r["detail"] else ""),
            verdict=r["verdict"], source=r["source"], claim_id=r["id"], group=r["group"],
            where=f"sphverify consistency ({Path(path).name})", key=f"consistency:{r['id']}:{seen[r['id']]}"))
    return rows


def attach_guards(rows: list[VerdictRow]) -> list[VerdictRow]:
    """List each regression guard under the rows of the claim it guards (``guard_rows``); the
    guard itself stays a row of the regression group (counted once, there)."""
    by_claim = {}
    for r in rows:
        if r.group != "regression" and r.claim_id:
            by_claim.setdefault(r.claim_id, []).append(r)
    for r in rows:
        if r.group == "regression" and r.guards in by_claim:
            for owner in by_claim[r.guards]:
                owner.guard_rows.append(r)
    return rows


def verdict_counts(rows: list[VerdictRow]) -> dict:
    """PASS / FAIL / INCONCLUSIVE over the rows (NOT RUN guards are not counted)."""
    return {v: sum(r.verdict == v for r in rows) for v in VERDICTS}


def group_counts(rows: list[VerdictRow]) -> dict:
    """``{group: {PASS: n, FAIL: n, INCONCLUSIVE: n, NOT RUN: n}}`` in the registry's order."""
    from sphverify.claims import GROUPS

    return {g: {v: sum(r.group == g and r.verdict == v for r in rows) for v in (*VERDICTS, NOT_RUN)}
            for g in GROUPS}


def fail_line(row: VerdictRow) -> str:
    """One line for a FAIL: what the source says beside what was measured."""
    return f"the source says: {row.expected} ({row.source}) / measured: {row.observed}"


def all_rows(study_dirs, threshold_rows_by_file: dict, consistency: Path | None) -> list[VerdictRow]:
    """Every verdict row of a reports folder (studies, thresholds files, consistency), each with
    its claim id and group, guards attached under their claims."""
    rows = []
    for d in study_dirs:
        rows.extend(study_rows(d))
    for path, trows in threshold_rows_by_file.items():
        rows.extend(threshold_verdict_rows(trows, path))
    if consistency is not None:
        rows.extend(consistency_verdict_rows(consistency))
    return attach_guards(rows)
