"""Checkpoint and restart: a run stopped mid-way and resumed equals the uninterrupted run bit for bit."""
import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import build_simulation


def _sim(case_name, **kw):
    case = load_case(case_name)
    return case, build_simulation(case, RunConfig.build(case, threads=1, **kw))


@pytest.mark.parametrize("diffusion", ["antuono", "antuono-lagged"])  # lagged: the gradient is state too
def test_resumed_run_is_bitwise_identical(tmp_path, diffusion):
    """Standing wave (walls, free surface, ghosts) with diffusion: stop after 2 of 4 outputs,
    resume in a fresh Simulation from the checkpoint, compare every array and record."""
    kw = dict(resolution=16, t_end=0.4, n_outputs=4, diffusion=diffusion, integrator="rk4")
    case, ref = _sim("standing-wave", **kw)
    times_ref, rec_ref = ref.run(0.4, n_outputs=4)

    ckpt = tmp_path / "run.ckpt.npz"
    case, first = _sim("standing-wave", **kw)
    # interrupt: run only the first half, checkpointing at each output
    first_half_steps = ref.n_steps // 2
    orig_step = first.step
    calls = {"n": 0}

    def step_then_maybe_die():
        if calls["n"] == first_half_steps:
            raise KeyboardInterrupt
        calls["n"] += 1
        orig_step()

    first.step = step_then_maybe_die
    try:
        first.run(0.4, n_outputs=4, checkpoint=ckpt)
    except KeyboardInterrupt:
        pass
    assert ckpt.exists()
    case, resumed = _sim("standing-wave", **kw)
    times, rec = resumed.run(0.4, n_outputs=4, checkpoint=ckpt)
    assert np.array_equal(times, times_ref)
    assert rec == rec_ref
    assert np.array_equal(resumed.state.pos, ref.state.pos) and np.array_equal(resumed.state.q, ref.state.q)
