"""Work-precision study, Pareto front, and the disabled-physics cost measurement."""

import numpy as np
import pytest

from solver import pairloop
from sphverify.frontier import pareto_front
from sphverify.config import ConfigError
from sphverify.io import read_dataset
from sphverify.bench.physics_cost import (
    _minimal_args,
    _taylor_green_sim,
    minimal_scheme5_pair_forces,
    minimal_scheme5_pair_forces_kernel_guard,
)
from sphverify.bench.workprecision import (
    QUICK,
    cheapest_for_target,
    cli_main,
    plot_workprecision,
    run_workprecision,
)


def test_pareto_front_of_a_known_set():
    cost = [1.0, 2.0, 3.0, 4.0, 2.0, 5.0, np.nan, 0.5, 6.0]
    err = [5.0, 3.0, 4.0, 1.0, 3.0, 0.5, 0.1, np.nan, 0.5]
    front = pareto_front(cost, err)
    # (3, 4) is dominated by (2, 3); duplicates (2, 3) both stay; NaN never on it; (6, 0.5) is
    # dominated by (5, 0.5) (equal error, higher cost)
    assert front.tolist() == [True, True, False, True, True, True, False, False, False]


def test_pareto_front_matches_brute_force_on_random_points():
    rng = np.random.default_rng(3)
    c, e = rng.lognormal(size=200), rng.lognormal(size=200)
    c[::17] = c[1]  # ties in cost
    front = pareto_front(c.reshape(20, 10), e.reshape(20, 10)).ravel()
    for i in range(200):
        dominated = any(c[j] <= c[i] and e[j] <= e[i] and (c[j] < c[i] or e[j] < e[i]) for j in range(200))
        assert front[i] == (not dominated)
    assert front.any()


def test_cheapest_for_target():
    cost = np.array([3.0, 1.0, 2.0, 1.0, np.nan])
    err = np.array([0.01, 0.5, 0.04, 0.04, 0.001])
    assert cheapest_for_target(cost, err, 0.05) == 3  # cost 1, error 0.04
    assert cheapest_for_target(cost, err, 0.02) == 0
    assert cheapest_for_target(cost, err, 0.001) is None  # the NaN-cost run does not count


@pytest.fixture(scope="module")
def quick():
    spec = dict(QUICK)
    return run_workprecision(cases=spec["cases"], schemes=spec["schemes"], resolutions=spec["resolutions"],
                             hdxs=spec["hdxs"], options=spec["options"], case_options=spec["case_options"],
                             target_error=0.05, progress=None)


def test_quick_dataset_dims_front_and_cheapest(quick, tmp_path):
    ds = quick
    assert ds.error.dims == ("case", "scheme", "resolution", "hdx")
    assert list(ds.case.values) == ["taylor-green", "oscillating-drop"]
    assert list(ds.resolution.values) == [10, 16, 24]  # union of the cases' resolutions
    assert str(ds.status.sel(case="oscillating-drop", resolution=16, scheme="5").values[0]) == "not_in_study"
    for c in ds.case.values:
        d = ds.sel(case=c)
        ran = d.status.values == "ok"
        assert ran.sum() == (4 if c == "taylor-green" else 2)
        assert np.all(d.error.values[ran] > 0) and np.all(d.run_time_s.values[ran] > 0)
        assert d.on_front.values.sum() >= 1
        # cheapest for the target: on the front, meets the target, and nothing meeting it is cheaper
        s, r, h = str(d.cheapest_scheme.values), int(d.cheapest_resolution), float(d.cheapest_hdx)
        x = d.sel(scheme=s, resolution=r, hdx=h)
        assert int(x.on_front) == 1 and float(x.error) <= 0.05
        ok = d.error.values <= 0.05
        assert float(x.pair_interactions) == pytest.approx(np.nanmin(d.pair_interactions.values[ok]))
        # the load-independent cost: RHS evaluations x pairs, more for finer runs; threads from the policy
        assert np.all(d.pair_interactions.values[ran] >= d.rhs_evaluations.values[ran] * d.n_particles.values[ran])
        assert np.all(d.threads.values[ran] >= 1)
    assert "load average" in ds.attrs["load_note"] and ds.attrs["loadavg_before"]
    path = tmp_path / "wp.png"
    plot_workprecision(ds, path)
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_cli_writes_dataset_and_rejects_bad_input(tmp_path):
    out = tmp_path / "wp.nc"
    assert cli_main(["--out", str(out), "--quick", "--cases", "taylor-green", "--schemes", "5", "--quiet"]) == 0
    ds = read_dataset(out)
    assert list(ds.scheme.values) == ["5"] and int(ds.on_front.sum()) >= 1
    with pytest.raises(ConfigError):
        cli_main(["--out", str(out), "--quick", "--cases", "hydrostatic"])
    with pytest.raises(ConfigError):
        cli_main(["--out", str(out), "--target-error", "-1"])
    with pytest.raises(ConfigError):
        cli_main(["--figure", str(tmp_path / "x.png")])  # no --out


def test_hand_stripped_loops_compute_what_the_compiled_out_build_computes():
    """The minimal scheme-5 loops (the reference of the disabled-physics cost) do the same
    arithmetic as the template without viscosity and diffusion: equal to round-off (measured
    bitwise equal). A perturbed lattice so that every pair term is non-zero."""
    sim = _taylor_green_sim(20, 1.3)
    sim.state.pos[:] += np.random.default_rng(0).uniform(-0.1, 0.1, sim.state.pos.shape) / 20
    sim.state.q[:] *= 1 + 1e-3 * np.random.default_rng(1).standard_normal(sim.n)
    terms = pairloop.pair_terms(sim)  # the build's compiled pair loop, through its public helper
    acc, dq = terms.acc, terms.dq
    assert np.abs(dq).max() > 0 and np.abs(acc).max() > 0
    for loop in (minimal_scheme5_pair_forces, minimal_scheme5_pair_forces_kernel_guard):
        args = _minimal_args(sim)
        loop(*args)
        np.testing.assert_allclose(args[-2], acc, rtol=1e-12, atol=1e-12 * np.abs(acc).max())
        np.testing.assert_allclose(args[-1], dq, rtol=1e-12, atol=1e-12 * np.abs(dq).max())


@pytest.mark.verify
def test_disabled_physics_costs_nothing():
    """Timing claims (noisy on a shared machine, hence verify-only and min-based): a term
    compiled in with a zero coefficient costs more than compiling it out, and the compiled-out
    build's pair loop is within 5 % of the hand-stripped loop with the kernel's q < 2 test."""
    from sphverify.bench.physics_cost import PHYSICS_BUILDS, disabled_physics_cost

    ds = disabled_physics_cost(resolution=100, hdx=1.3, repeats=31, sample_s=0.05, progress=None)
    label = {b[1]: k for k, b in enumerate(PHYSICS_BUILDS)}
    r = ds.loop_ratio_of_min.values
    assert r[label["MG with mu = 0 + Antuono"]] > 1.03
    assert ds.ratio_of_min.values[label["MG + Antuono with delta = 0"]] > 1.3
    t = ds.loop_min_s.values
    assert t[label["both compiled out"]] / t[label["hand-stripped + the kernel's q < 2 test"]] < 1.05
