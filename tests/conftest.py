"""Shared particle sets for the solver tests (small, so a cold Numba cache compiles quickly)."""
import textwrap

import numpy as np
import pytest

from solver import Box, LinearEOS, Particles


def disc_blob(n_side=24, radius=1.0, seed=0, swirl=0.3, jitter=0.1):
    """A free disc of particles (non-periodic) with a random smooth velocity field and a
    pressure bump, so that every term of the right-hand side is active."""
    dx = 2.0 * radius / n_side
    g = (np.arange(n_side) + 0.5) * dx - radius
    X, Y = np.meshgrid(g, g, indexing="ij")
    pos = np.column_stack([X.ravel(), Y.ravel()])
    pos = pos[np.hypot(pos[:, 0], pos[:, 1]) < radius]
    rng = np.random.default_rng(seed)
    pos = pos + rng.uniform(-jitter * dx, jitter * dx, pos.shape)
    x, y = pos[:, 0], pos[:, 1]
    vel = np.column_stack([0.2 * x - swirl * y + 0.1 * np.sin(3 * y), -0.2 * y + swirl * x + 0.1 * np.cos(2 * x)])
    eos = LinearEOS(c0=10.0)
    p = 0.5 * (1.0 - x**2 - y**2)
    particles = Particles(pos=pos, vel=vel, rho=eos.density(p), volume=dx * dx)
    box = Box((-3.0, -3.0), (3.0, 3.0), (False, False))
    return particles, box, dx, eos


@pytest.fixture
def blob():
    return disc_blob()


def write_held_case(folder, hold_while: str):
    """A Taylor-Green case file ``folder/held_case.py`` whose metrics, from the first output
    after t = 0, wait while ``hold_while`` (an expression of ``config``) holds and the file
    ``folder/release`` does not exist: a run held in progress until the test creates that file,
    so a signal sent to a sweep meets it running on any machine. Returns the release path."""
    release = folder / "release"
    (folder / "held_case.py").write_text(textwrap.dedent(f"""
        import pathlib
        import time

        from sphverify.cases.taylor_green import TaylorGreen

        RELEASE = pathlib.Path({str(release)!r})


        class Held(TaylorGreen):
            name = "held-tg"

            def metrics(self, sim, t, config):
                while {hold_while} and t > 0 and not RELEASE.exists():
                    time.sleep(0.05)
                return super().metrics(sim, t, config)


        CASE = Held()
        """))
    return release
