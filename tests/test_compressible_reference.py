"""The weakly-compressible Taylor-Green reference (sphverify.references.taylor_green_compressible):
its equations against the exact solution, its own convergence, the O(Ma^2) law of the model
error, and the case metrics built on it."""
from __future__ import annotations

import math

import numpy as np
import pytest

import sphverify.references.taylor_green_compressible as wc
from sphverify.cases.taylor_green import CASE, relative_l1

RE = 100.0


def _points(n=2000, seed=1):
    return np.random.default_rng(seed).random((n, 2))


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    # every test marches into its own cache folder (none reads another test's or the user's)
    monkeypatch.setenv("SPHVERIFY_CACHE_DIR", str(tmp_path / "cache"))
    wc.solution.cache_clear()
    yield
    wc.solution.cache_clear()


def _exact_rates(sol):
    """Spectral velocity and density rates of the initial state, on the collocation grid."""
    s0 = sol.initial_state()
    rates = sol._rhs(s0)
    return [sol._backward(f) for f in rates]


@pytest.mark.parametrize("mach", [0.3, 0.1, 0.03])
def test_initial_rates_are_the_incompressible_ones_to_order_mach_squared(mach):
    # Push the exact solution through the reference's right-hand side: at t = 0 the velocity
    # rate of the incompressible vortex is b u (b = -8 pi^2 / Re); the weakly-compressible
    # one differs by -grad p (1/rho - 1) and nu lap u (1/rho - 1), |1/rho - 1| <= |p| / c^2
    # <= Ma^2 / 2, so |du/dt - b u| <= (|grad p| + nu |lap u|) Ma^2 / 2 <= (pi + 0.08) Ma^2 / 2
    # (theory); a sign error in any term would be O(1).
    sol = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, mach, modes=16))
    drho, du, dv = _exact_rates(sol)
    n = sol.n
    x = np.arange(n) / n
    X, Y = np.meshgrid(x, x, indexing="ij")
    k = 2 * math.pi
    b = CASE.decay_rate(RE)
    u, v = -np.cos(k * X) * np.sin(k * Y), np.sin(k * X) * np.cos(k * Y)
    err = max(np.abs(du - b * u).max(), np.abs(dv - b * v).max())
    assert err <= (math.pi + 0.08) * mach**2 / 2
    # continuity: div u = 0 exactly, so d rho / dt = -u . grad rho = -(u . grad p) / c^2 (linear EOS)
    px = 0.25 * 2 * k * np.sin(2 * k * X)
    py = 0.25 * 2 * k * np.sin(2 * k * Y)
    assert np.abs(drho - (-(u * px + v * py) * mach**2)).max() < 1e-12


def test_reference_starts_at_the_exact_solution_and_metric_scores_it_exact():
    pos = _points()
    ue = CASE.exact_velocity(pos, 0.0, RE)
    uwc = CASE.compressible_velocity(pos, 0.0, RE, 0.1)
    assert np.abs(uwc - ue).max() < 1e-13  # trigonometric interpolation of the initial modes
    assert relative_l1(ue, ue, ue) == 0.0
    # the same metric on the reference itself: zero discretisation error for the flow it defines
    later = CASE.compressible_velocity(pos, 0.3, RE, 0.1)
    assert relative_l1(later, CASE.compressible_velocity(pos, 0.3, RE, 0.1), ue) == 0.0


def test_reference_converges_in_modes_and_time_step(monkeypatch):
    # Ma 0.2 (few acoustic steps), t = 0.3: 48 modes at CFL 0.25 against 64 modes at CFL 0.125;
    # measured 1.4e-8 of U at Ma 0.1, t = 1 (48 / 0.25 against 96 / 0.125); bound 1e-7 (the
    # RK4 time error dominates, 16x smaller per halving)
    pos = _points(500)
    coarse = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=48)).velocity(pos, 0.3)
    monkeypatch.setattr(wc, "CFL", 0.125)
    fine = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=64)).velocity(pos, 0.3)
    assert np.abs(coarse - fine).max() < 1e-7


def test_model_error_is_order_mach_squared():
    # The low-Mach expansion: the slow (vortical) part of the weakly-compressible flow differs
    # from the incompressible one at O(Ma^2). Its amplitude on the exact mode (a projection, so
    # the acoustic waves, orthogonal to it, do not enter) must fall 4x when Ma halves: measured
    # 3.99 at t = 0.4 and 4.0 at t = 1 for Ma 0.1 -> 0.05; 3 % band for the O(Ma^4) remainder
    # at Ma 0.2 -> 0.1. The L1 error at one instant also carries the acoustic waves, whose
    # phase at fixed t depends on c0 = U / Ma, so it is not a clean Ma^2 probe.
    n = 64
    x = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, x, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    t = 0.4
    ue = CASE.exact_velocity(pos, t, RE)
    amp = []
    for ma in (0.2, 0.1):
        u = CASE.compressible_velocity(pos, t, RE, ma)
        amp.append(np.sum(u * ue) / np.sum(ue * ue) - 1.0)
        assert relative_l1(u, ue, ue) > 1e-4  # the model error is there (1e-3 at Ma 0.1, t = 1)
    assert amp[1] > 0  # the weakly-compressible vortex decays more slowly (measured)
    assert amp[0] / amp[1] == pytest.approx(4.0, rel=0.03)


def test_requests_in_any_order_give_the_same_state():
    pos = _points(300)
    sol = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2), cache=False)
    late = sol.velocity(pos, 0.25)
    early = sol.velocity(pos, 0.1)
    fresh = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2), cache=False)
    assert np.array_equal(fresh.velocity(pos, 0.1), early)
    assert np.array_equal(fresh.velocity(pos, 0.25), late)


def _direct_march(sol, times):
    """The flow at ``times`` (ascending) by whole base steps and one partial RK4 step: the
    evaluation without interpolation in time."""
    s, n, out = sol.initial_state(), 0, []
    for t in times:
        while (n + 1) * sol.dt <= t:
            s, n = sol._rk4(s, sol.dt), n + 1
        rest = t - n * sol.dt
        st = sol._rk4(s, rest) if rest > 0 else s
        out.append(np.stack([st[f][np.ix_(sol._rows, sol._cols)] for f in (1, 2)]))
    return out


def test_interpolation_in_time_is_far_below_the_references_own_error():
    # The stored nodes (every NODE_EVERY steps) interpolated by a degree-9 Lagrange polynomial
    # against a direct march to the same (off-node) times, Ma 0.1, Re 100: measured 1.4e-11 of U
    # at t = 0.0123 (one-sided stencil at the start), 1.1e-11 at 0.31, 2e-13 at 1.9. Bound 1e-10,
    # 100x below the reference's own time error (about 1e-8 of U, CFL). Too coarse a node spacing
    # (16 steps) or stencil (4 nodes) fails it (measured 2.5e-8 at 8 steps, 10 nodes).
    pos = _points(400)
    sol = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.1), cache=False)
    times = [0.0123, 0.0377, 0.31, 0.4567]
    for t, coef in zip(times, _direct_march(sol, times)):
        direct = sol._evaluate(coef, pos).T
        assert np.abs(sol.velocity(pos, t) - direct).max() < 1e-10
    # at a node's time the interpolant is the node itself
    t_node = 7 * sol.node_dt
    assert np.abs(sol.coefficients(t_node) - sol._node(7)).max() == 0.0


def test_unresolved_reference_escalates_its_modes(monkeypatch):
    # 16 modes keep shells up to 5, whose coefficients are about 1e-5 of the largest at t = 0.2:
    # the reference must refuse them and move up until the outermost shell is below tolerance
    pos = _points(300)
    with pytest.raises(wc.Unresolved, match="use more modes"):
        wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=16)).velocity(pos, 0.2)
    monkeypatch.setattr(wc, "MODES", 16)
    wc.solution.cache_clear()
    try:
        got = wc.reference_velocity(RE, 0.2, "linear", pos, 0.2)
    finally:
        wc.solution.cache_clear()
    want = wc.Solution(wc.WeaklyCompressibleTaylorGreen(RE, 0.2, modes=48)).velocity(pos, 0.2)
    assert np.abs(got - want).max() < 1e-7


@pytest.mark.parametrize("field, value, match", [
    ("mach", 0.0, "mach"), ("mach", 0.5, "mach"), ("re", -1.0, "re"), ("eos", "ideal", "eos"),
    ("modes", 15, "modes"),
])
def test_bad_parameters_are_refused(field, value, match):
    kwargs = dict(re=RE, mach=0.1, eos="linear", modes=32)
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        wc.WeaklyCompressibleTaylorGreen(**kwargs)


def test_tait_reference_matches_linear_to_order_mach_squared():
    # The Tait EOS differs from the linear one by p'(rho) = c^2 (rho/rho0)^6 = c^2 (1 + O(Ma^2)):
    # the two flows differ by O(Ma^2) times the model error, i.e. O(Ma^4) (measured 0.22 Ma^4
    # at Ma 0.2, t = 0.3; bound Ma^4)
    pos = _points(500)
    lin = CASE.compressible_velocity(pos, 0.3, RE, 0.2, "linear")
    tait = CASE.compressible_velocity(pos, 0.3, RE, 0.2, "tait")
    d = np.abs(lin - tait).max()
    assert 0 < d < 0.2**4


def test_case_metrics_score_the_reference_flow_as_exact_discretisation():
    # Push the weakly-compressible flow itself through the case's metrics: a particle set
    # carrying u_wc has zero discretisation error, and its velocity error is exactly the
    # compressibility error (the same formula and normalisation).
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    config = RunConfig.build(CASE, resolution=16, t_end=0.1, n_outputs=1, threads=1, mach=0.2)
    sim = build_simulation(CASE, config)
    t = 0.15
    sim.state.vel[:] = CASE.compressible_velocity(sim.state.pos, t, config.re, config.mach, config.eos)
    m = CASE.metrics(sim, t, config)
    assert m["discretisation_error_l1"] == 0.0
    assert m["compressibility_error_l1"] == m["velocity_error_l1"] > 1e-4


def _chunks(tmp_path):
    return sorted((tmp_path / "cache" / "references").glob("*/chunk_*.npz"))


def test_a_second_process_loads_the_march_and_extends_it(tmp_path):
    # A fresh Solution (another process) loads every chunk the first one marched, marches no
    # step for those times, gives bitwise the same velocities, and extends the march on disk
    # for a later time instead of starting again from t = 0.
    flow = wc.WeaklyCompressibleTaylorGreen(RE, 0.2)
    pos = _points(200)
    first = wc.Solution(flow)
    want = [first.velocity(pos, t) for t in (0.3, 0.05)]
    marched = first.steps_marched
    assert marched > 0 and len(_chunks(tmp_path)) == marched // (wc.NODE_EVERY * wc.CHUNK_NODES)
    again = wc.Solution(flow)
    got = [again.velocity(pos, t) for t in (0.3, 0.05)]
    assert again.steps_marched == 0 and again.chunks_loaded == len(_chunks(tmp_path))
    assert all(np.array_equal(g, w) for g, w in zip(got, want))
    n_before = len(_chunks(tmp_path))
    later = again.velocity(pos, 0.3 + 2 * wc.CHUNK_NODES * again.node_dt)
    assert len(_chunks(tmp_path)) > n_before  # extended, the old chunks kept
    assert again.steps_marched <= (len(_chunks(tmp_path)) - n_before) * wc.NODE_EVERY * wc.CHUNK_NODES
    cold = wc.Solution(flow, cache=False)
    assert np.array_equal(cold.velocity(pos, 0.3 + 2 * wc.CHUNK_NODES * cold.node_dt), later)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "tampered", "header"])
def test_a_bad_cache_file_is_discarded_and_recomputed(tmp_path, capsys, damage):
    # A chunk that is not a zip, is cut short, carries edited numbers under a valid format, or
    # belongs to another chunk: removed, reported on stderr, marched again (never fatal, never
    # used); the result is that of a clean march.
    flow = wc.WeaklyCompressibleTaylorGreen(RE, 0.2)
    pos = _points(100)
    want = wc.Solution(flow).velocity(pos, 0.1)
    path = _chunks(tmp_path)[0]
    if damage == "garbage":
        path.write_bytes(b"not a numpy file")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    else:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        if damage == "tampered":
            arrays["nodes"] = arrays["nodes"] * 1.01  # the compressibility error would move 1 %
        else:
            arrays["header"] = np.frombuffer(b"another chunk", dtype=np.uint8)
        np.savez(path, **arrays)
    wc._warned.clear()
    again = wc.Solution(flow)
    got = again.velocity(pos, 0.1)
    assert again.steps_marched > 0  # recomputed, not used
    assert np.array_equal(got, want)
    assert "discarded the reference cache file" in capsys.readouterr().err
    wc.Solution(flow).velocity(pos, 0.1)  # the rewritten file is sound again
    assert "discarded" not in capsys.readouterr().err


def test_two_processes_at_once_march_each_chunk_once(tmp_path):
    # Two processes asking for the same flow at the same moment: the flow's lock makes the
    # second wait and load what the first wrote, so the chunks are marched once in all and
    # both get the same numbers.
    import json
    import os
    import subprocess
    import sys

    code = ("import json, numpy as np, sphverify.references.taylor_green_compressible as wc\n"
            "s = wc.Solution(wc.WeaklyCompressibleTaylorGreen(100.0, 0.2))\n"
            "v = s.velocity(np.array([[0.3, 0.7]]), 0.2)\n"
            "print(json.dumps([s.steps_marched, v.tolist()]))")
    env = {**os.environ, "SPHVERIFY_CACHE_DIR": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env, text=True)
             for _ in range(2)]
    outs = [json.loads(p.communicate(timeout=300)[0]) for p in procs]
    assert outs[0][1] == outs[1][1]
    n_chunks = len(_chunks(tmp_path))
    assert outs[0][0] + outs[1][0] == n_chunks * wc.NODE_EVERY * wc.CHUNK_NODES


def test_stale_cache_folders_are_pruned(tmp_path):
    folder = wc.references_dir()
    stale = folder / "taylor_green_wc_0123456789abcdef0123_deadbeef"
    stale.mkdir()
    (stale / "chunk_000000.npz").write_bytes(b"old")
    current = folder / f"taylor_green_wc_0123456789abcdef0123_{wc._source_tag()}"
    current.mkdir()
    # another source's folder in use today (another checkout may be running) stays
    assert wc.prune_stale_references(folder) == [] and stale.is_dir()
    import os
    import time

    day_ago = time.time() - 2 * 24 * 3600
    for p in (stale, stale / "chunk_000000.npz"):
        os.utime(p, (day_ago, day_ago))
    removed = wc.prune_stale_references(folder)
    assert removed == [stale] and not stale.exists() and current.is_dir()


@pytest.mark.parametrize("options", [dict(mach=1e-4, t_end=0.5), dict(mach=0.001, t_end=1.0),
                                     dict(re=1e6, t_end=1.0)])
def test_a_reference_too_long_to_compute_is_refused_before_any_work(options):
    # Ma 1e-4 or 1e-3 (its step is proportional to Ma: 1.9e5 steps at 1e-3 to t = 1, 199 s
    # measured by a user), or Re 1e6 (48 modes do not resolve it: the estimate counts every
    # level of the mode ladder, 48 .. 192 modes, 3.1e5 48-mode-equivalent steps, at least 155 s
    # at an optimistic 0.5 ms a step; a user waited 400 s): refused before any work, in one
    # line naming the way out and the override; --reference none or --allow-large accepts it.
    from sphverify.config import ConfigError, RunConfig
    from sphverify.cost import check_cost

    config = RunConfig.build(CASE, resolution=12, **options)
    with pytest.raises(ConfigError, match=r"reference.*--reference none.*--allow-large") as info:
        check_cost(CASE, config)
    assert "\n" not in str(info.value)
    if "re" in options:
        assert "192 modes" in str(info.value)
    check_cost(CASE, config, allow_large=True)
    check_cost(CASE, RunConfig.build(CASE, resolution=12, reference="none", **options))


def test_the_default_reference_is_accepted_and_a_warm_one_costs_nothing():
    # the study's Ma 0.05 path to t = 1 (4,480 steps) is well inside the budget cold, and once
    # on disk its estimate is zero steps (nothing to march)
    cold = wc.estimate_cost(RE, 0.05, "linear", 1.0, budget_s=CASE.reference_budget_s)
    assert cold.steps == {48: cold.steps[48]} and 4000 < cold.steps[48] < 5000
    assert cold.steps[48] * 2.2e-3 < CASE.reference_budget_s / 10  # work, not seconds: the documented step
    pos = _points(10)
    wc.reference_velocity(RE, 0.2, "linear", pos, 0.1)
    assert wc.estimate_cost(RE, 0.2, "linear", 0.1).seconds == 0.0


def test_a_tiny_mach_number_is_a_range_error():
    from sphverify.config import ConfigError, RunConfig

    with pytest.raises(ConfigError, match=r"mach.*1e-09"):
        RunConfig.build(CASE, resolution=12, mach=1e-300)


def test_a_killed_and_resumed_run_scores_exactly_as_a_straight_one(tmp_path):
    # A run stopped mid-way (after its second output was checkpointed) and resumed in a "new
    # process" (the in-memory reference dropped, the disk cache partly filled by the first
    # attempt) records bitwise the same series, reference metrics included: the reference at a
    # time is interpolated from the same stored nodes whatever was marched or loaded before.
    from sphverify.config import RunConfig
    from sphverify.runner import run_case

    config = RunConfig.build(CASE, resolution=12, t_end=0.1, n_outputs=4, threads=1, mach=0.2)
    straight = run_case(CASE, config)
    wc.solution.cache_clear()
    for folder in (tmp_path / "cache" / "references").iterdir():  # the new process starts cold
        for f in folder.iterdir():
            f.unlink()

    class Killed(Exception):
        pass

    def kill_after(step, n_steps, t):
        if step == n_steps // 2 + 1:
            raise Killed

    ckpt = tmp_path / "c.npz"
    with pytest.raises(Killed):
        run_case(CASE, config, progress=kill_after, checkpoint=ckpt)
    assert ckpt.is_file()
    wc.solution.cache_clear()
    resumed = run_case(CASE, config, checkpoint=ckpt)
    assert set(resumed.data_vars) == set(straight.data_vars)
    for name in straight.data_vars:
        np.testing.assert_array_equal(resumed[name].values, straight[name].values, err_msg=name)
    assert "discretisation_error_l1" in straight
