"""The claims registry: every verdict row comes from an entry with a checkable source and a
tolerance whose origin is stated; rows without one are refused. Fast (no runs): the registry,
the case expectations, the study files, the shipped thresholds and verdict rows built from
synthetic datasets."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from sphverify.cases import builtin_cases, load_case
from sphverify.check import load_thresholds
from sphverify.claims import CLAIMS, GROUPS, LECTURE, REGRESSION, Claim, validate
from sphverify.config import ConfigError
from sphverify.sweep import load_study

ROOT = Path(__file__).resolve().parents[1]
STUDIES = sorted((ROOT / "studies").glob("*.toml"))
THRESHOLD_FILES = sorted((ROOT / "reference_data").glob("thresholds*.toml"))


@pytest.mark.parametrize("cid", sorted(CLAIMS))
def test_every_entry_is_complete(cid):
    assert validate(CLAIMS[cid]) == [], validate(CLAIMS[cid])
    assert CLAIMS[cid].group in GROUPS


def test_a_band_without_an_origin_or_a_source_is_refused():
    good = CLAIMS["drop.energy-decay"]
    assert validate(dataclasses.replace(good, tolerance_origin="")), "a band with no stated origin"
    assert validate(dataclasses.replace(good, tolerance_origin="looks right")), "an origin not in the list"
    assert validate(dataclasses.replace(good, source="")), "no source"
    assert validate(dataclasses.replace(good, source="Smith 2020")), "a source a reader cannot check"
    assert validate(dataclasses.replace(good, low=None)), "a band without its bounds"
    lecture = CLAIMS["cons.I4-surface"]
    assert validate(dataclasses.replace(lecture, source=CLAIMS["cons.perturbed"].source)), \
        "a lecture claim that does not quote the lecture"


def test_every_case_expectation_names_a_claim():
    for name in builtin_cases():
        case = load_case(name)
        for e in case.expectations:
            assert e.claim in CLAIMS, (name, e)
            entry = CLAIMS[e.claim]
            # a convergence claim needs the exact value it measures the distance from
            assert entry.kind in ("order", "band"), (name, e.claim)
            assert entry.exact is not None or entry.kind == "band", e.claim


@pytest.mark.parametrize("study", STUDIES, ids=lambda p: p.stem)
def test_every_study_claim_is_registered(study):
    s = load_study(study)
    conv = s.convergence
    if not conv:
        return
    paths = conv.get("paths") or []
    # the study's own claim, or one per path: no convergence row without a source
    assert conv.get("claim") or (paths and all(p.get("claim") for p in paths)), study.name
    for cid in [conv.get("claim")] + [p.get("claim") for p in paths]:
        assert cid is None or cid in CLAIMS
    if conv.get("expected_order") is not None and conv.get("claim"):
        entry = CLAIMS[conv["claim"]]
        if entry.expected_order is not None:
            # the study's own number must not contradict its claim's
            assert entry.expected_order == conv["expected_order"], study.name


@pytest.mark.parametrize("path", THRESHOLD_FILES, ids=lambda p: p.name)
def test_every_shipped_threshold_names_a_claim(path):
    for t in load_thresholds(path):
        assert t.claim in CLAIMS, t.label
        if t.origin == "regression":
            assert CLAIMS[t.claim].kind in ("guard", "order"), t.label


def test_an_unknown_claim_in_a_study_or_a_threshold_is_refused(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('case = "taylor-green"\n[sweep]\nresolution = [16, 32]\n[convergence]\n'
                     'metric = "velocity_error_l1"\nclaim = "no.such-claim"\n')
    with pytest.raises(ConfigError, match="no.such-claim"):
        load_study(study)
    th = tmp_path / "t.toml"
    th.write_text('[[threshold]]\ncase = "taylor-green"\nmetric = "x"\nmax = 1.0\norigin = "regression"\n'
                  'claim = "no.such-claim"\n')
    with pytest.raises(ConfigError, match="no.such-claim"):
        load_thresholds(th)


# ------------------------------------------------------------------ rows from synthetic data


def _drop_study(errors: dict, claim_by_path: dict, metric="period_error"):
    """A combined dataset of the drop with declared paths and the given errors per (hdx, res)."""
    hdx = sorted({h for h, _ in errors})
    res = sorted({r for _, r in errors})
    err = np.full((len(hdx), len(res)), np.nan)
    status = np.full(err.shape, "not_in_study", dtype=object)
    for (h, r), e in errors.items():
        err[hdx.index(h), res.index(r)] = e
        status[hdx.index(h), res.index(r)] = "ok"
    paths = []
    for name, (where, law, cid) in claim_by_path.items():
        d = {"name": name, "where": where, "claim": cid}
        if law:
            d["hdx_law"] = law
        paths.append(d)
    settings = {"metric": metric, "against": "resolution", "claim": "drop.period.path", "paths": paths}
    return xr.Dataset({f"final_{metric}": (("hdx", "resolution"), err), metric: (("hdx", "resolution"), err),
                       "status": (("hdx", "resolution"), status)},
                      coords={"hdx": hdx, "resolution": res},
                      attrs={"axes": '["hdx", "resolution"]', "convergence": json.dumps(settings), "case": "oscillating-drop",
                             "metric_kinds": json.dumps({metric: "error"})})


def test_floor_and_path_claims_on_exact_data():
    # fixed h/dx 1.5: e = 4e-3 + 0.1 h (a floor); path h/dx = 1.5 (res/8)^0.25: e = 0.5 dx^0.75
    law = {"coefficient": 1.5, "exponent": 0.25, "reference": 8.0}
    errors = {(1.5, r): 4e-3 + 0.1 * 1.5 / r**2 for r in (8, 12, 16, 24)}
    errors.update({(round(1.5 * (r / 8) ** 0.25, 4), r): 0.5 * (1.0 / r) ** 0.75 for r in (8, 12, 16, 24)})
    ds = _drop_study(errors, {"h/dx 1.5": ({"hdx": 1.5}, None, "drop.period.fixed-hdx"),
                              "path": ({}, law, "drop.period.path")})
    from sphverify.convergence import convergence_from_study
    from sphverify.verdicts import convergence_rows

    table = convergence_from_study(ds).set_index("path")
    assert table.loc["h/dx 1.5", "verdict"] == "PASS" and "stalls" in table.loc["h/dx 1.5", "reason"]
    assert table.loc["path", "order"] == pytest.approx(0.75, abs=1e-3)
    assert table.loc["path", "verdict"] == "PASS"
    rows = convergence_rows(ds, "s", Path("x"))
    for r in rows:
        assert r.claim_id in CLAIMS and r.source == CLAIMS[r.claim_id].source and r.group == LECTURE
    # a line that keeps converging at fixed h/dx shows no floor: INCONCLUSIVE, not PASS
    errors2 = {(1.5, r): 0.1 * (1.5 / r) for r in (8, 12, 16, 24)}
    ds2 = _drop_study(errors2, {"h/dx 1.5": ({"hdx": 1.5}, None, "drop.period.fixed-hdx")})
    assert convergence_from_study(ds2).iloc[0]["verdict"] == "INCONCLUSIVE"
    # growing error at fixed h/dx is not a floor: FAIL
    errors3 = {(1.5, r): 0.1 * (r / 8) for r in (8, 12, 16, 24)}
    ds3 = _drop_study(errors3, {"h/dx 1.5": ({"hdx": 1.5}, None, "drop.period.fixed-hdx")})
    assert convergence_from_study(ds3).iloc[0]["verdict"] == "FAIL"
    # a signed error passing zero (-5 %, -1.3 %, +0.2 %, +1.25 %: the wave at h/dx 1.5) gives |e|
    # falling, then rising: not a divergence, INCONCLUSIVE
    errors4 = dict(zip([(1.5, r) for r in (8, 12, 16, 24)], [0.052, 0.013, 0.002, 0.0125]))
    ds4 = _drop_study(errors4, {"h/dx 1.5": ({"hdx": 1.5}, None, "drop.period.fixed-hdx")})
    assert convergence_from_study(ds4).iloc[0]["verdict"] == "INCONCLUSIVE"


def test_a_study_row_without_a_claim_is_detected():
    # a study file older than the registry: its rows carry no claim id, which the registry test
    # of the verdict page (tests/test_claims_pages.py) refuses
    law = {"coefficient": 1.5, "exponent": 0.25, "reference": 8.0}
    errors = {(round(1.5 * (r / 8) ** 0.25, 4), r): 0.5 * (1.0 / r) ** 0.75 for r in (8, 12, 16)}
    ds = _drop_study(errors, {"path": ({}, law, None)})
    settings = json.loads(ds.attrs["convergence"])
    settings.pop("claim")
    settings["paths"][0].pop("claim")
    ds.attrs["convergence"] = json.dumps(settings)
    from sphverify.verdicts import convergence_rows

    assert [r.claim_id for r in convergence_rows(ds, "s", Path("x"))] == [""]


def test_guard_claims_are_regression_group():
    for c in CLAIMS.values():
        if c.kind in ("guard", "diagnostic"):
            assert c.group == REGRESSION, c.id
        assert isinstance(c, Claim)
