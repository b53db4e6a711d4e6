"""Bad input to the Simulation API is refused with a one-line error naming the parameter,
before any work (no step, no right-hand side): the rows of test_bad_input.py's API style for
the time loop and the particle set (kept here: that file's table is the README's)."""
import numpy as np
import pytest


def _lattice(n=12):
    dx = 1.0 / n
    g = (np.arange(n) + 0.5) * dx
    X, Y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack([X.ravel(), Y.ravel()]), dx


def _sim(**kw):
    """A 12 x 12 periodic lattice at rest (the same small system as test_bad_input.py's)."""
    from solver import Box, LinearEOS, Simulation

    pos, dx = _lattice()
    base = dict(particles=_particles(), box=Box((0, 0), (1, 1), (True, True)), h=1.5 * dx, eos=LinearEOS(c0=10.0),
                threads=1)
    base.update(kw)
    return Simulation(**base)


def _particles(**kw):
    from solver import Particles

    pos, dx = _lattice()
    base = dict(pos=pos, vel=np.zeros_like(pos), rho=1.0, volume=dx * dx)
    base.update(kw)
    return Particles(**base)


def _far_particle_open_box():
    from solver import Box

    pos, dx = _lattice()
    pos[5] = 1e12  # a grid of 1e12 / h cells was a MemoryError or "negative dimensions"
    return _sim(particles=_particles(pos=pos), box=Box((0, 0), (1, 1), (False, False)))


# (what is wrong, a callable, expected fragment of the message)
BAD_SIMULATION_INPUTS = [
    ("a time step of 1e-300 (2e298 steps; it looped for ever)", lambda: _sim(dt=1e-300).run(0.02),
     "dt: 1e-300 needs 2e+298 steps to reach t_end 0.02, more than the 100,000,000 steps"),
    ("rho of the wrong length", lambda: _particles(rho=np.ones(5)),
     "particles: rho must be one number or one per particle (144), got shape (5,)"),
    ("volume of the wrong length", lambda: _particles(volume=np.ones((144, 2))),
     "particles: volume must be one number or one per particle (144)"),
    ("complex velocities (the imaginary part was dropped with a warning)",
     lambda: _particles(vel=np.zeros((144, 2)) + 1j), "particles: vel must hold real numbers, got dtype complex128"),
    ("complex positions", lambda: _particles(pos=_lattice()[0] * (1 + 0j)), "particles: pos must hold real numbers"),
    ("string densities", lambda: _particles(rho="1"), "particles: rho must hold real numbers"),
    ("fractional n_outputs", lambda: _sim().run(0.02, n_outputs=2.5),
     "n_outputs: expected an integer >= 1 (output intervals), got 2.5"),
    ("boolean n_outputs", lambda: _sim().run(0.02, n_outputs=True), "n_outputs: expected an integer >= 1"),
    ("zero n_outputs", lambda: _sim().run(0.02, n_outputs=0), "n_outputs: expected an integer >= 1"),
    ("outputs closer than the time step", lambda: _sim(dt=0.01).run(0.02, n_outputs=4),
     "n_outputs: 4 outputs over t_end 0.02 are 0.005 apart, less than the time step 0.01; at most 2"),
    ("NaN end time", lambda: _sim().run(float("nan")), "t_end: expected a finite end time > 0"),
    ("a particle at 1e12 outside an open box", _far_particle_open_box,
     "particles: particle 5 at (1e+12, 1e+12) is outside the box's non-periodic axis 0, [0, 1]"),
]


@pytest.mark.parametrize("what, call, fragment", BAD_SIMULATION_INPUTS, ids=[r[0] for r in BAD_SIMULATION_INPUTS])
def test_bad_simulation_input_is_refused(what, call, fragment):
    with pytest.raises(ValueError) as e:
        call()
    message = str(e.value)
    assert fragment in message and "\n" not in message, message


def test_refused_run_does_no_work():
    """The refusals of ``run`` come before the first step and the first right-hand side."""
    sim = _sim(dt=1e-300)
    with pytest.raises(ValueError):
        sim.run(0.02)
    with pytest.raises(ValueError):
        sim.run(0.02, n_outputs=2.5)
    assert sim.step_count == 0 and sim.n_rhs == 0 and sim.time == 0.0


def test_a_far_particle_on_a_periodic_axis_is_wrapped():
    """On a periodic axis a far particle is not an error: it is wrapped into the box (1e12 is
    a multiple of the unit box, so the particle lands at its lattice offset mod 1)."""
    pos, dx = _lattice()
    pos[5] = pos[5] + 1e6
    sim = _sim(particles=_particles(pos=pos))
    f = sim.current_fields()["pos"]
    assert np.all((f >= 0) & (f < 1))
    assert np.allclose(f[5], _lattice()[0][5], atol=1e-9)
