"""A study's perturbation axis (``[perturbation]``): each point run once per value, the
combined dataset reports each scalar's spread beside it, and a convergence verdict that the
perturbation flips is INCONCLUSIVE (sphverify.convergence.convergence_with_spread)."""
import json
import math

import numpy as np
import pytest
import xarray as xr

from sphverify.config import ConfigError
from sphverify.cost import estimate_cost
from sphverify.convergence import INCONCLUSIVE, PASS, convergence_with_spread
from sphverify.sweep.combine import add_spread
from sphverify.sweep.study import parse_study, plan_runs

BASE = {"case": "taylor-green", "fixed": {"scheme": "5", "t_end": 0.05, "n_outputs": 2, "threads": 1},
        "sweep": {"resolution": [12, 16]}}


def _study(**extra):
    return parse_study({**BASE, **extra}, source="s.toml")


def test_dt_scale_axis_scales_the_step_and_keeps_the_nominal_run():
    study = _study(perturbation={"dt_scale": [0.99, 1.0, 1.01]})
    assert study.axes == ("dt_scale", "resolution") and len(study.points) == 6
    runs = {(r.point["resolution"], r.point["dt_scale"]): r for r in plan_runs(study)}
    plain = {r.point["resolution"]: r for r in plan_runs(_study())}
    for res in (12, 16):
        # the unperturbed member is the study's run without the axis, option for option
        assert runs[res, 1.0].config.resolved() == plain[res].config.resolved()
        dt0 = estimate_cost(study.case, runs[res, 1.0].config).dt
        for scale in (0.99, 1.01):  # the step itself moves by the factor (through the CFL, 0.5 for RK4)
            cfg = runs[res, scale].config
            assert cfg.resolved()["cfl"] == pytest.approx(0.5 * scale, rel=1e-15)
            assert estimate_cost(study.case, cfg).dt == pytest.approx(dt0 * scale, rel=1e-12)


@pytest.mark.parametrize("table, fragment", [
    ({"dt_scale": [0.99, 1.01]}, "dt_scale: must include 1.0"),
    ({"dt_scale": [1.0]}, "expected a list of at least 2 values"),
    ({"dt_scale": [1.0, 5.0]}, "dt_scale: expected numbers in [0.5, 2]"),
    ({"dt_scale": [1.0, 1.01], "seed": [1, 2]}, "expected one key"),
    ({"resolution": [12, 16]}, "resolution is swept or fixed already"),
    ({"seed": [1, 1]}, "repeated value"),
])
def test_bad_perturbation_tables_are_refused(table, fragment):
    with pytest.raises(ConfigError, match=None) as e:
        _study(perturbation=table)
    assert fragment in str(e.value) and "[perturbation]" in str(e.value)


def test_dt_scale_is_refused_where_the_cfl_does_not_set_the_step():
    """Re 1: the viscous limit 0.125 h^2 / nu (1.1e-3 at res 16) is below the acoustic
    0.5 h / c0 (4.7e-3), so scaling the CFL would not scale dt: refused, not a silent no-op."""
    study = _study(perturbation={"dt_scale": [1.0, 1.01]}, fixed={**BASE["fixed"], "re": 1.0})
    with pytest.raises(ConfigError, match="the viscous or body-force limit sets it"):
        plan_runs(study)


def _combined(errors: dict, status=None):
    """A combined dataset over resolution x dt_scale with ``final_velocity_error_l1`` =
    ``errors[scale]`` (one value per resolution 16, 32, 64)."""
    scales = sorted(errors)
    res = [16, 32, 64]
    values = np.array([errors[s] for s in scales], float)
    st = np.full(values.shape, "ok", dtype=object) if status is None else status
    ds = xr.Dataset({"final_velocity_error_l1": (("dt_scale", "resolution"), values),
                     "status": (("dt_scale", "resolution"), st)},
                    coords={"dt_scale": scales, "resolution": res})
    p = {"axis": "dt_scale", "values": scales, "nominal": 1.0}
    ds.attrs.update(axes=json.dumps(["dt_scale", "resolution"]), fixed="{}",
                    convergence=json.dumps({"metric": "velocity_error_l1", "expected_order": 2.0}))
    return add_spread(ds, p)


def test_spread_is_reported_beside_each_scalar():
    e = {0.99: [4e-2, 1e-2, 2.5e-3], 1.0: [4e-2, 1e-2, 2.4e-3], 1.01: [4.1e-2, 1e-2, 2.6e-3]}
    ds = _combined(e)
    assert np.allclose(ds["final_velocity_error_l1_spread"].values, [1e-3, 0.0, 2e-4], rtol=1e-12, atol=1e-18)
    status = np.full((3, 3), "ok", dtype=object)
    status[2, 1] = "unstable"  # a member that did not finish: no spread to report
    ds = _combined(e, status)
    assert math.isnan(float(ds["final_velocity_error_l1_spread"].sel(resolution=32)))


def test_a_verdict_the_step_perturbation_flips_is_inconclusive():
    """Unperturbed: errors 4x per halving, order 2.0 >= 1.8, PASS. At dt_scale 1.01 the finest
    error is 2.5x higher (a chaotic event at the finest point): least-squares order 1.34 over
    the fixed range, FAIL. So the verdict is INCONCLUSIVE, with the orders and their spread."""
    good = [4e-2, 1e-2, 2.5e-3]
    bad = [4e-2, 1e-2, 6.25e-3]
    ds = _combined({0.99: good, 1.0: good, 1.01: bad})
    row = convergence_with_spread(ds, "velocity_error_l1", expected_order=2.0, fit_range=(16, 64)).iloc[0]
    flipped_order = np.polyfit(np.log(1.0 / np.array([16, 32, 64])), np.log(bad), 1)[0]
    assert flipped_order < 1.8
    assert row["order_members"] == pytest.approx((2.0, 2.0, flipped_order), abs=1e-6)
    assert row["order_spread"] == pytest.approx(2.0 - flipped_order, abs=1e-6)
    assert row["verdict_members"] == ("PASS", "PASS", "FAIL")
    assert row["verdict"] == INCONCLUSIVE and "FAIL at dt_scale = 1.01" in row["reason"]
    assert row["error_finest_spread"] == pytest.approx(6.25e-3 - 2.5e-3, rel=1e-12)

    # every member passes: the verdict stands, with its spread
    ds = _combined({0.99: [4e-2, 1e-2, 2.6e-3], 1.0: good, 1.01: [4e-2, 1e-2, 2.4e-3]})
    row = convergence_with_spread(ds, "velocity_error_l1", expected_order=2.0, fit_range=(16, 64)).iloc[0]
    assert row["verdict"] == PASS and row["order"] == pytest.approx(2.0, abs=1e-9)
    assert "at dt_scale = 0.99 / 1.0 / 1.01" in row["reason"] and "PASS at every one" in row["reason"]
    assert 0 < row["order_spread"] < 0.1


def test_seed_axis_perturbs_the_lattice_by_its_amplitude():
    """``seed = [1, 2, 3]`` with a fixed ``perturbation = 1e-6`` (fraction of dx): three runs
    per point, nominal the first seed; their initial lattices differ by at most 1e-6 dx per
    coordinate (the amplitude), and are not the same."""
    study = _study(perturbation={"seed": [1, 2, 3]}, fixed={**BASE["fixed"], "perturbation": 1e-6})
    assert study.perturbation["nominal"] == 1 and study.axes == ("resolution", "seed")
    runs = [r for r in plan_runs(study) if r.point["resolution"] == 16]
    pos = [study.case.setup(r.config).particles.pos for r in runs]
    dx = 1.0 / 16
    for p in pos[1:]:
        d = np.abs(p - pos[0])
        d = np.minimum(d, 1.0 - d)  # periodic unit box
        assert 0 < d.max() <= 2e-6 * dx * (1 + 1e-9)


def _expectation_combined(ratios: dict):
    """A combined dataset over dt_scale x resolution (24, 32, 48) whose runs have
    ``decay_rate_ratio`` = ``ratios[scale]``, judged by the claim ``tg.decay-rate``."""
    scales, res = sorted(ratios), [24, 32, 48]
    values = np.array([ratios[s] for s in scales], float)
    config = np.array([[json.dumps({"case": "taylor-green", "resolution": r, "cfl": 0.5 * s, "t_end": 1.0})
                        for r in res] for s in scales], dtype=object)
    ds = xr.Dataset({"decay_rate_ratio": (("dt_scale", "resolution"), values),
                     "status": (("dt_scale", "resolution"), np.full(values.shape, "ok", dtype=object)),
                     "config": (("dt_scale", "resolution"), config)},
                    coords={"dt_scale": scales, "resolution": res})
    ds.attrs.update(axes=json.dumps(["dt_scale", "resolution"]), fixed="{}", convergence="{}",
                    perturbation=json.dumps({"axis": "dt_scale", "values": scales, "nominal": 1.0}))
    return ds


def test_an_expectation_is_one_row_and_inconclusive_where_the_perturbation_flips_it():
    """A case expectation over a perturbed study: one row per claim and path (the members'
    cfl values do not make lines of their own), judged by the same spread rule as the
    convergence rows. Unperturbed: |ratio - 1| = 0.08 / 0.045 / 0.02 (order 1.96 >= 1, PASS);
    at dt_scale 1.01 the finest distance is 0.06 (order 0.4 < 1, FAIL): INCONCLUSIVE."""
    from sphverify.cases import load_case
    from sphverify.verdicts import Expectation, FAIL, INCONCLUSIVE as INC, expectation_rows_with_spread

    case = load_case("taylor-green")

    class Case:  # the built-in case with one expectation, on the metric the fake runs carry
        name = case.name
        expectations = (Expectation("tg.decay-rate", "decay_rate_ratio"),)

    good, flipped = [1.08, 1.045, 1.02], [1.08, 1.045, 1.06]
    rows = expectation_rows_with_spread(_expectation_combined({0.99: good, 1.0: good, 1.01: flipped}), Case(), "s")
    assert len(rows) == 1 and rows[0].verdict == INC and "1.01: FAIL" in rows[0].observed
    rows = expectation_rows_with_spread(_expectation_combined({0.99: flipped, 1.0: flipped, 1.01: flipped}),
                                        Case(), "s")
    assert len(rows) == 1 and rows[0].verdict == FAIL and "the same verdict at every dt_scale" in rows[0].observed
