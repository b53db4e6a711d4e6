"""Asking for more or fewer outputs does not change the answer: the time step is the physics'
and the CFL's (docs/output_timing.md), so the same run with 2, 3, 7 or 50 outputs ends in the
same particle state, bit for bit, with the same summary metrics; a run stopped and resumed
from its checkpoint equals the uninterrupted one bit for bit, its last partial step included."""
import math

import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import build_simulation, run_case
from sphverify.results import run_scalars

# Taylor-Green res 16, h/dx 1.5, RK4 at CFL 0.5: dt = 0.5 h / c0 = 0.0046875, so t_end 0.25 is
# 53 whole steps and a last partial step of 1/3 dt; 50 outputs still lie on distinct steps.
# delta+ shifting: the partial step's shift is scaled, so it is exercised too.
OPTIONS = dict(resolution=16, hdx=1.5, t_end=0.25, reference="none", shifting="delta-plus", threads=1,
               snapshots=2)
OUTPUT_COUNTS = (2, 3, 7, 50)


@pytest.fixture(scope="module")
def runs():
    case = load_case("taylor-green")
    return {n: run_case(case, RunConfig.build(case, n_outputs=n, **OPTIONS)) for n in OUTPUT_COUNTS}


def test_outputs_do_not_change_the_step_or_the_final_state(runs):
    first = runs[OUTPUT_COUNTS[0]]
    dt = first.attrs["dt"]
    assert dt == 0.5 * (1.5 / 16) / 10.0  # cfl h / c0 (c0 = U / Mach = 10): no rounding for outputs
    assert first.attrs["n_steps"] == math.floor(0.25 / dt) + 1 == 54  # 53 whole steps + the partial one
    for n, ds in runs.items():
        assert ds.attrs["status"] == "ok", ds.attrs["failure"]
        assert ds.attrs["dt"] == dt and ds.attrs["n_steps"] == first.attrs["n_steps"], n
        assert ds.time.values[-1] == 0.25 and ds.sizes["time"] == n + 1
        for field in ("x", "y", "u", "v", "rho", "pressure"):  # the last snapshot is at t_end
            assert np.array_equal(ds[field].values[-1], first[field].values[-1]), (n, field)
        # every scalar (final_* values, the case's summary), bit for bit
        assert run_scalars(ds).keys() == run_scalars(first).keys()
        for name, value in run_scalars(first).items():
            if name not in ("wall_time_s", "run_time_s"):
                assert run_scalars(ds)[name] == value or (math.isnan(value) and math.isnan(run_scalars(ds)[name])), \
                    (n, name)


def test_outputs_are_at_the_nearest_step_and_record_its_time(runs):
    """Output k is the step end nearest k t_end / n (at most half a step away), and its
    recorded time is that step's, a whole multiple of dt (the last: t_end)."""
    for n, ds in runs.items():
        dt, t = ds.attrs["dt"], ds.time.values
        requested = np.linspace(0.0, 0.25, n + 1)
        assert np.all(np.abs(t - requested) <= 0.5 * dt * (1 + 1e-12)), n
        steps = t[:-1] / dt
        assert np.allclose(steps, np.round(steps), rtol=0, atol=1e-9), n
        # the exact solution is evaluated at the recorded time: max_speed_exact = U exp(b t)
        assert np.allclose(ds.max_speed_exact.values, np.exp(-8 * math.pi**2 / 100.0 * t), rtol=1e-13)


def test_records_shared_by_two_output_counts_are_identical(runs):
    """A step recorded by two runs (here 7 and 50 outputs share t = 0 and t_end, and the steps
    both choose) carries the same diagnostics and metrics."""
    a, b = runs[7], runs[50]
    common = np.intersect1d(a.time.values, b.time.values)
    assert common.size >= 2
    for name, var in a.data_vars.items():
        if var.dims == ("time",):
            assert np.array_equal(var.sel(time=common).values, b[name].sel(time=common).values), name


def test_too_many_outputs_are_refused_before_any_work():
    """Outputs closer than dt would share a step: refused (the step is never shrunk)."""
    case = load_case("taylor-green")
    sim = build_simulation(case, RunConfig.build(case, **OPTIONS))
    with pytest.raises(ValueError, match=r"n_outputs: 60 outputs over t_end 0.25 .* at most 53"):
        sim.run(0.25, n_outputs=60)
    assert sim.step_count == 0 and sim.n_rhs == 0


def test_resume_with_a_last_partial_step_is_bitwise(tmp_path):
    """Stop after 30 of 54 steps (checkpoints at outputs), resume in a fresh Simulation: the
    times, the records and the final state (after the partial step) equal the uninterrupted
    run's bit for bit; a resume with another output plan is refused."""
    case = load_case("taylor-green")
    cfg = RunConfig.build(case, n_outputs=5, **OPTIONS)
    ref = build_simulation(case, cfg)
    times_ref, rec_ref = ref.run(0.25, n_outputs=5)
    assert ref.n_steps == 54

    ckpt = tmp_path / "tg.ckpt.npz"
    first = build_simulation(case, cfg)
    orig_step = first.step

    def step_then_stop(*a):
        if first.step_count == 30:
            raise KeyboardInterrupt
        orig_step(*a)

    first.step = step_then_stop
    with pytest.raises(KeyboardInterrupt):
        first.run(0.25, n_outputs=5, checkpoint=ckpt)
    with pytest.raises(ValueError, match="made by a run to t_end 0.25 with 5 outputs"):
        build_simulation(case, cfg).run(0.25, n_outputs=7, checkpoint=ckpt)
    resumed = build_simulation(case, cfg)
    times, rec = resumed.run(0.25, n_outputs=5, checkpoint=ckpt)
    assert np.array_equal(times, times_ref) and rec == rec_ref
    for a in ("pos", "vel", "q"):
        assert np.array_equal(getattr(resumed.state, a), getattr(ref.state, a)), a
    assert resumed.time == ref.time == 0.25


def test_symplectic_with_a_partial_step_is_output_independent():
    """The Verlet scheme carries its last evaluation into the next step (first same as last):
    valid for a step of any length, so the partial step changes nothing either. dt = 0.25 h /
    c0 = 0.00234375: t_end 0.25 is 106 steps and 2/3 of one."""
    case = load_case("taylor-green")
    finals = []
    for n in (3, 50):
        ds = run_case(case, RunConfig.build(case, n_outputs=n, integrator="symplectic", **OPTIONS))
        assert ds.attrs["status"] == "ok" and ds.attrs["n_steps"] == 107
        finals.append(ds)
    for field in ("x", "y", "u", "v", "rho"):
        assert np.array_equal(finals[0][field].values[-1], finals[1][field].values[-1]), field
    assert float(finals[0].energy_balance_residual[-1]) == float(finals[1].energy_balance_residual[-1])
