"""The PySPH benchmark's pure parts (no PySPH needed): its error is the case's own metric (the
run scored by ``sphverify.external.score``) and scores the exact solution 0, the equal-error interpolation is exact on a power law, and bad
options are refused before any work."""
import math

import numpy as np
import pytest

from sphverify.cases.taylor_green import CASE
from sphverify.config import ConfigError
from sphverify.bench.peer import DEFAULT_OURS, parse_options, score_peer_run
from sphverify.frontier import loglog_interpolate


def _peer_run(pos, vels, times):
    from sphverify.external.format import ParticleRun

    n = len(pos)
    fields = {"x": np.tile(pos[:, 0], (len(times), 1)), "y": np.tile(pos[:, 1], (len(times), 1)),
              "u": np.stack([v[:, 0] for v in vels]), "v": np.stack([v[:, 1] for v in vels]),
              "m": np.full((len(times), n), 1.0 / n)}
    return ParticleRun(np.array(times), fields, {"code_name": "PySPH", "code_version": "test"})


def test_exact_solution_scores_zero():
    """The benchmark's error is the scored run's: PySPH's exact state scores 0 at every time."""
    n = 37
    x, y = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    pos = np.column_stack([x.ravel(), y.ravel()])
    times = [0.0, 0.7, 2.0]
    ds = score_peer_run(_peer_run(pos, [CASE.exact_velocity(pos, t, 100.0) for t in times], times), n, 100.0)
    assert np.max(ds["velocity_error_l1"].values) < 1e-14


def test_peer_error_is_the_case_metric():
    n = 20
    x, y = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    pos = np.column_stack([x.ravel(), y.ravel()])
    rng = np.random.default_rng(1)
    vel = CASE.exact_velocity(pos, 1.0, 100.0) + 1e-3 * rng.standard_normal((n * n, 2))
    ue = CASE.exact_velocity(pos, 1.0, 100.0)
    expected = np.hypot(*(vel - ue).T).sum() / np.hypot(*ue.T).sum()
    ds = score_peer_run(_peer_run(pos, [CASE.exact_velocity(pos, 0.0, 100.0), vel], [0.0, 1.0]), n, 100.0)
    got = float(ds["velocity_error_l1"].values[-1])
    assert got == pytest.approx(expected, rel=1e-13)
    assert got == CASE.velocity_error_l1(pos, vel, 1.0, 100.0)


def test_interpolation_is_exact_on_a_power_law():
    errors = [0.1, 0.05, 0.03, 0.02]  # in order of resolution
    cost = lambda e: 3.0 * e**-2.5  # noqa: E731
    costs = [cost(e) for e in errors]
    for target, extrapolated in ((0.07, False), (0.04, False), (0.021, False), (0.01, True), (0.2, True)):
        c, extrap, (i, j) = loglog_interpolate(errors, costs, target)
        assert c == pytest.approx(cost(target), rel=1e-12)
        assert extrap is extrapolated
        assert j == i + 1 or extrap
    # the bracketing neighbours are used, not the nearest pair
    _, _, pair = loglog_interpolate(errors, costs, 0.04)
    assert pair == (1, 2)
    # below the smallest error: the two smallest-error points
    _, _, pair = loglog_interpolate(errors, costs, 0.01)
    assert pair == (2, 3)


def test_interpolation_refuses_bad_points():
    with pytest.raises(ValueError):
        loglog_interpolate([0.1], [1.0], 0.1)
    with pytest.raises(ValueError):
        loglog_interpolate([0.1, -0.05], [1.0, 2.0], 0.07)
    assert math.isfinite(loglog_interpolate([0.1, 0.05], [1.0, 4.0], 0.07)[0])


@pytest.mark.parametrize("argv, message", [
    (["--nx", "30"], "--nx"),
    (["--nx", "30", "x"], "--nx"),
    (["--nx", "30", "2"], "--nx"),
    (["--t-end", "0"], "--t-end"),
    (["--t-end", "nan"], "--t-end"),
    (["--re", "0.5"], "--re"),
    (["--ours", "--scheme 9"], "--scheme"),
    (["--ours", "--t-end 1"], "--t-end"),
    (["--ours", ""], "--ours"),
    (["--ours", "--scheme 4 --diffusion antuono"], "--diffusion"),
    (["--out", "peer.txt"], "--out"),
    (["--bogus"], "--bogus"),
])
def test_bad_options_raise(argv, message, tmp_path):
    argv = argv if "--out" in argv else [*argv, "--out", str(tmp_path / "peer.nc")]
    with pytest.raises(ConfigError, match=message):
        parse_options(argv)


def test_good_options_create_nothing(tmp_path):
    opts = parse_options(["--nx", "40", "30", "--out", str(tmp_path / "b" / "peer.nc"),
                          "--peer-venv", str(tmp_path / "v"), "--work", str(tmp_path / "w")])
    assert opts.nx == (30, 40) and opts.t_end == 2.0 and opts.re == 100.0
    assert len(opts.ours_args) == len(DEFAULT_OURS)
    assert not any(tmp_path.iterdir())


def test_equal_error_table_on_a_power_law():
    from sphverify.bench.peer import equal_error, markdown

    cost = lambda e: 2.0 * e**-3.0  # noqa: E731
    peer = [dict(nx=nx, n_particles=nx * nx, n_steps=10 * nx, dt=0.1 / nx, error=e, solver_s=cost(e),
                 process_s=cost(e) + 1.0, cache_warm=True, load_before=[1.0], load_after=[1.0])
            for nx, e in ((30, 0.1), (40, 0.05), (50, 0.03))]
    ours = [dict(label=f"o{k}", n_particles=1, n_steps=1, dt=0.1, error=e, solver_s=s, process_s=s + 2.0,
                 load_before=[1.0], load_after=[1.0]) for k, (e, s) in enumerate(((0.04, 1.0), (0.06, 2.0)))]
    rows = equal_error(peer, ours)
    assert rows[0]["peer_solver_s"] == pytest.approx(cost(0.04), rel=1e-12) and not rows[0]["extrapolated"]
    assert rows[0]["ratio_solver"] == pytest.approx(cost(0.04), rel=1e-12)
    assert rows[0]["from_nx"] == "40-50" and rows[0]["measured_nx"] == 50
    # the second of ours is beaten by the first (smaller error, cheaper)
    assert [r["ours_cheapest"] for r in rows] == [True, False]
    assert "| o0 |" in markdown(peer, ours, rows, [1.0], [1.0])
