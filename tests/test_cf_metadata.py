"""Every dataset sphverify writes follows CF-1.10 (``sphverify.cf.conform``): the global
``Conventions``, ``title``, ``history``, ``source`` and provenance (version, git commit); per
variable a ``long_name`` and a ``units`` that the UDUNITS-2 parser (``cf_units``) reads, and
reads as what it means (the case scales "L/U" are dimensionless, "1", with the scale in
``units_scale``: UDUNITS would take "L" for litre); a coordinate variable for every dimension.

A tiny version of each writer runs here: a run of every built-in case, a study's combined
dataset, the operator-consistency study, the stability study, the work-precision study, the
solver benchmark and the goals benchmark."""
import numpy as np
import pytest
import xarray as xr

from sphverify.cases import builtin_cases, load_case
from sphverify.cf import PHYSICAL_UNITS, SCALE_ATTR
from sphverify.config import RunConfig
from sphverify.io import read_dataset, write_dataset
from sphverify.runner import run_case
from sphverify.sweep import parse_study, run_study
from sphverify.units import simplify_units

cf_units = pytest.importorskip("cf_units")  # the UDUNITS-2 parser of the CF conventions (test extra)


def assert_cf(path):
    """The file at ``path`` as a netCDF tool sees it (no sphverify reader in between)."""
    with xr.open_dataset(path, decode_times=False) as ds:
        attrs = ds.attrs
        assert attrs["Conventions"] == "CF-1.10"
        for key in ("title", "history", "source", "sphverify_version", "git_commit"):
            assert str(attrs.get(key, "")).strip(), f"global attribute {key} missing in {path}"
        bad = {}
        for name in ds.variables:
            a = ds[name].attrs
            if not str(a.get("long_name", "")).strip():
                bad[name] = "no long_name"
                continue
            units = a.get("units")
            if units is None:
                bad[name] = "no units"
                continue
            try:
                cf_units.Unit(units)
            except ValueError as e:
                bad[name] = f"units {units!r} not UDUNITS: {e}"
                continue
            # a parseable string is not enough ("L" is a litre): only the physical units
            # sphverify means; a case scale is dimensionless with the scale beside it
            if units not in PHYSICAL_UNITS:
                bad[name] = f"units {units!r} is not one sphverify means"
            if SCALE_ATTR in a and units != "1":
                bad[name] = f"a scale {a[SCALE_ATTR]!r} on a dimensional unit {units!r}"
        assert not bad, bad
        no_coordinate = [d for d in ds.dims if d not in ds.variables]
        assert not no_coordinate, no_coordinate


def test_udunits_reads_case_scales_wrongly_which_is_why_they_are_split():
    # the reason for units "1" + units_scale: UDUNITS parses "L/U" without complaint, as litres
    assert cf_units.Unit("L").is_convertible(cf_units.Unit("m3"))
    assert simplify_units("L (U/L)") == "U"
    assert simplify_units("rho0 H^4 (sqrt(g/H))^2 per unit depth per unit depth") == "rho0 H^3 g per unit depth"
    assert simplify_units("rho0 H^4 (sqrt(g/H))^3") == "rho0 H^2 g sqrt(H g)"
    assert simplify_units("1/(L/U)") == "U/L"
    assert simplify_units("rho0 R^2 Omega^2") == "rho0 R^2 Omega^2"


@pytest.mark.parametrize("name", list(builtin_cases()))
def test_run_datasets_are_cf(name, tmp_path):
    case = load_case(name)
    ds = run_case(case, RunConfig.build(case, resolution=12, t_end=0.05, n_outputs=2, threads=1, snapshots=1))
    path = write_dataset(ds, tmp_path / "run.nc")
    assert_cf(path)
    with xr.open_dataset(path) as raw:
        # the scale is kept beside the CF unit, simplified
        assert raw["time"].attrs["units"] == "1"
        assert raw["time"].attrs[SCALE_ATTR] == simplify_units(case.units["time"])
        assert raw["snapshot"].size == 1 and raw["snapshot_time"].attrs[SCALE_ATTR] == raw["time"].attrs[SCALE_ATTR]
        assert "per unit depth per unit depth" not in raw["kinetic_energy"].attrs["long_name"]
    back = read_dataset(path)  # sphverify's reader gives the writers' case-scale units back
    assert back["time"].attrs["units"] == case.units["time"]
    assert back["kinetic_energy"].attrs["units"] == case.units["energy"]
    assert not back["kinetic_energy"].attrs["long_name"].endswith("]")
    # written again: still one scale in the long name, one more history line
    again = write_dataset(back, tmp_path / "again.nc")
    with xr.open_dataset(again) as raw:
        assert raw["kinetic_energy"].attrs["long_name"].count("[") == 1
        assert len(raw.attrs["history"].splitlines()) == 2


def test_combined_dataset_is_cf(tmp_path):
    study = parse_study({"case": "taylor-green", "fixed": {"t_end": 0.02, "n_outputs": 2, "threads": 1},
                         "sweep": {"resolution": [12, 16]}}, output=tmp_path / "s")
    run_study(study, progress=False)
    assert_cf(tmp_path / "s" / "combined.nc")
    for run in (tmp_path / "s" / "runs").glob("*.nc"):
        assert_cf(run)
    combined = read_dataset(tmp_path / "s" / "combined.nc")
    assert combined["final_velocity_error_l1"].attrs["units"] == "1"
    assert combined["resolution"].attrs["units"] == "1/L"


def test_consistency_dataset_is_cf(tmp_path):
    from sphverify.consistency import write_study
    from sphverify.consistency.study import StudyPlan, run_consistency_study

    plan = StudyPlan(kernels=("wendland-c2",), hdx=(2.0,), resolutions=(20, 40), hdx_fixed_h=(1.5, 2.0),
                     eps=(0.5,), eps_resolutions=(20, 40), max_pairs=2e5)
    ds = run_consistency_study(plan=plan)
    path = write_study(ds, tmp_path / "consistency.nc")
    assert_cf(path)
    with xr.open_dataset(path) as raw:
        assert "oint" not in raw["weak_div_boundary"].attrs["long_name"]


def test_stability_dataset_is_cf(tmp_path):
    from sphverify.stability import cli_main

    out = tmp_path / "stability.nc"
    assert cli_main(["--out", str(out), "--cases", "taylor-green", "--schemes", "5", "--viscosities", "mg",
                     "--diffusions", "none", "--integrators", "rk4", "--quiet"]) == 0
    assert_cf(out)


def test_workprecision_datasets_are_cf(tmp_path):
    from sphverify.bench.physics_cost import disabled_physics_cost
    from sphverify.bench.workprecision import run_workprecision

    ds = run_workprecision(cases=("taylor-green",), schemes=("5",), resolutions={"taylor-green": (12,)},
                           hdxs=(1.5,), options=dict(viscosity="mg", integrator="rk4", diffusion="none"),
                           case_options={"taylor-green": dict(t_end=0.02)}, target_error=0.5, progress=None)
    assert_cf(write_dataset(ds, tmp_path / "wp.nc"))
    cost = disabled_physics_cost(resolution=12, repeats=1, sample_s=0.001, progress=lambda *a: None)
    assert_cf(write_dataset(cost, tmp_path / "physics_cost.nc"))


def test_bench_datasets_are_cf(tmp_path, monkeypatch):
    from sphverify.bench import goals as bench_goals, throughput as bench

    assert_cf(write_dataset(bench.run_benchmark(resolutions=(12,), hdxs=(1.5,), threads=(1,), repeats=1),
                            tmp_path / "bench.nc"))
    # the goals at tiny sizes; the cold start (a fresh process) and the thread phases left out
    monkeypatch.setattr(bench_goals, "cold_start", lambda: (np.nan, np.nan))
    monkeypatch.setattr(bench_goals, "thread_ratios", lambda resolution: None)
    # (the measured values of the replaced parts do not matter here: only the dataset's metadata)
    monkeypatch.setattr(bench_goals, "cfl_accuracy", lambda: [(1.0, 10, 0.01, 0.1)])
    monkeypatch.setattr(bench_goals, "symplectic_rhs_per_step", lambda: 2.0)
    monkeypatch.setattr(bench_goals, "diffusion_ratio", lambda resolution: (1.2, 1.1, {"antuono": 1e-3,
                                                                                        "antuono-lagged": 1e-3,
                                                                                        "none": 1e-3}))
    ds = bench_goals.run_goals(resolution=12, thread_resolution=12, progress=lambda *a: None)
    assert_cf(write_dataset(ds, tmp_path / "goals.nc"))


def test_peer_comparison_variables_get_units():
    # the PySPH comparison (sphverify.bench.peer) needs PySPH to run, so its dataset's variable names are
    # checked against the unit rules directly: every one gets a unit (none would fail the CF check)
    from sphverify.cf import default_units

    names = ([f"peer_{k}" for k in ("nx", "n_particles", "n_steps", "error", "solver_s", "setup_s", "process_s",
                                      "cache_warm", "load1_before", "load1_after")]
             + [f"ours_{k}" for k in ("resolution", "n_particles", "n_steps", "error", "solver_s", "process_s",
                                      "load1_before")]
             + [f"equal_error_{k}" for k in ("peer_solver_s", "peer_process_s", "extrapolated", "from_nx",
                                             "ratio_solver", "ratio_process", "ours_cheapest", "measured_nx",
                                             "measured_solver_s", "measured_ratio_solver")])
    units = {n: default_units(n) for n in names}
    assert None not in units.values(), units
    assert units["peer_solver_s"] == "s" and units["peer_nx"] == "1"
