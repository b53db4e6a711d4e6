"""A user case whose metrics or summary raise keeps what the run recorded and says where."""
import json

import pytest

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import run_case

CASE = '''
import numpy as np
from solver import Box, Particles
from sphverify.cases.base import Case, Setup, lattice


class Faulty(Case):
    name = "faulty-shear"
    default_t_end = 0.05  # 8 steps of 0.00625 (0.5 h / c0 at res 12): 4 outputs every 2 steps

    def setup(self, config):
        n = config.resolution
        dx = 1.0 / n
        pos = lattice(n, n, dx)
        vel = np.column_stack([np.sin(2 * np.pi * pos[:, 1]), np.zeros(len(pos))])
        return Setup(particles=Particles(pos=pos, vel=vel, rho=1.0, volume=dx * dx),
                     box=Box((0, 0), (1, 1), (True, True)), h=config.hdx * dx, dx=dx, c0=10.0)

    def metrics(self, sim, t, config):
        if t > FAIL_METRICS_AFTER:
            raise RuntimeError("metric broke")
        return {"speed": float(np.abs(sim.state.vel).max())}

    def summary(self, times, series, config):
        if FAIL_SUMMARY:
            raise KeyError("no such series")
        return {"n": float(len(times))}


FAIL_METRICS_AFTER = {after}
FAIL_SUMMARY = {summary}
CASE = Faulty()
'''


def _run(tmp_path, after, summary):
    f = tmp_path / "faulty.py"
    f.write_text(CASE.replace("{after}", str(after)).replace("{summary}", str(summary)))
    case = load_case(str(f))
    return run_case(case, RunConfig.build(case, resolution=12, n_outputs=4, threads=1)), f


def test_a_failing_summary_keeps_the_series(tmp_path):
    ds, f = _run(tmp_path, after=1e9, summary=True)
    assert ds.attrs["status"] == "error"
    failure = json.loads(ds.attrs["failure"])
    assert failure["reason"] == "case summary raised" and "KeyError" in failure["error"]
    assert failure["file"] == str(f) and failure["line"] > 0
    assert ds["speed"].size == 5 and ds["kinetic_energy"].size == 5  # every output kept


def test_a_failing_metric_keeps_the_outputs_before_it(tmp_path):
    ds, _ = _run(tmp_path, after=0.02, summary=False)
    assert ds.attrs["status"] == "error"
    failure = json.loads(ds.attrs["failure"])
    assert failure["reason"] == "case metrics raised" and "metric broke" in failure["error"]
    assert 0.02 < failure["time"] <= 0.026
    # outputs every 0.0125 (2 steps): t = 0 and 0.0125 are recorded, the metric raises at t = 0.025
    assert ds["speed"].size == 2 and list(ds["time"].values) == pytest.approx([0.0, 0.0125])
