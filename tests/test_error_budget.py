"""The error-budget table of the report (sphverify.report.budget): its arithmetic and which
part it names as the floor."""
from __future__ import annotations

import math

import pytest

from sphverify.report.budget import error_budget_rows
from sphverify.results import RunRecord


def _run(res, cfl, mach, total, disc, model, status="ok", **extra):
    config = dict(case="taylor-green", resolution=res, cfl=cfl, mach=mach, hdx=1.2, scheme="corrected", threads=1,
                  **extra)
    scalars = {"final_velocity_error_l1": total, "final_discretisation_error_l1": disc,
               "final_compressibility_error_l1": model}
    return RunRecord(label=f"r{res}-{cfl}-{mach}", case="taylor-green", status=status, error="", config=config,
                     scalars=scalars)


def test_half_cfl_partner_splits_time_and_space_and_names_the_floor():
    runs = [_run(25, 0.5, 0.1, 4e-3, 4.0e-3, 1e-3), _run(25, 0.25, 0.1, 3e-3, 3.0e-3, 1e-3),
            _run(100, 0.5, 0.1, 1e-3, 2.0e-4, 1e-3), _run(100, 0.25, 0.1, 1e-3, 1.5e-4, 1e-3)]
    rows = {(d["resolution"], d["cfl"]): d for d in error_budget_rows(runs)}
    coarse = rows[(25, 0.5)]
    assert coarse["time"] == pytest.approx(1.0e-3) and coarse["space"] == pytest.approx(3.0e-3)
    assert coarse["floor"] == "space"
    assert coarse["floor_share"] == pytest.approx(3.0 / 5.0)
    fine = rows[(100, 0.5)]
    assert fine["floor"] == "compressibility"
    # the CFL 0.25 runs have no quarter-CFL partner: two parts only
    assert math.isnan(rows[(25, 0.25)]["time"])
    assert rows[(25, 0.25)]["floor"] == "discretisation"


def test_a_negative_time_part_counts_by_its_size():
    # halving the step made it worse by 2e-3: the time-step part (magnitude) is the floor
    runs = [_run(50, 0.5, 0.1, 1e-3, 1e-3, 2e-4), _run(50, 0.25, 0.1, 3e-3, 3e-3, 2e-4)]
    row = [d for d in error_budget_rows(runs) if d["cfl"] == 0.5][0]
    assert row["time"] == pytest.approx(-2e-3)
    assert row["floor"] == "space"  # S = 3e-3 > |T| = 2e-3 > C
    runs = [_run(50, 0.5, 0.1, 1e-3, 5e-3, 2e-4), _run(50, 0.25, 0.1, 3e-3, 1e-3, 2e-4)]
    row = [d for d in error_budget_rows(runs) if d["cfl"] == 0.5][0]
    assert row["floor"] == "time step"


def test_partner_must_match_in_everything_but_the_step():
    runs = [_run(50, 0.5, 0.1, 1e-3, 1e-3, 2e-4), _run(50, 0.25, 0.05, 3e-3, 3e-3, 5e-5),
            _run(50, 0.25, 0.1, 3e-3, 3e-3, 2e-4, kernel="wendland-c2")]
    row = [d for d in error_budget_rows(runs) if d["cfl"] == 0.5][0]
    assert math.isnan(row["time"]) and row["floor"] == "discretisation"


def test_failed_runs_and_runs_without_the_parts_are_left_out():
    runs = [_run(25, 0.5, 0.1, 4e-3, 4e-3, 1e-3, status="unstable"), _run(35, 0.5, 0.1, 2e-3, math.nan, 1e-3)]
    assert error_budget_rows(runs) == []
