"""The time loop: a step (integrator, neighbour upkeep, shifting, check), the output times
and the run with its observer, progress and checkpoints."""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from solver.health import SimulationUnstable
from solver.integrators import SymplecticVerlet
from solver.validation import _real

# Simulation.run refuses a run of more steps (a dt of 1e-300 would otherwise loop for ever);
# 1e8 steps of the smallest run (4 particles, ~20 us a step) are half an hour
MAX_RUN_STEPS = 100_000_000
# t_end within this fraction of a step of a whole number of steps: no last partial step
SNAP_FRACTION = 1e-9


class TimeLoop:
    """``Simulation``'s time loop: one step, the output plan and the run (a mixin: it reads the
    simulation's fields)."""

    def step(self, dt=None):
        """One step of ``self.dt``, or of ``dt`` (the run's last, partial step: ``dt < self.dt``;
        the delta+ shift, a displacement per step proportional to the step, is scaled by
        ``dt / self.dt``)."""
        t_start = time.perf_counter()
        numba.set_num_threads(self.threads)  # another Simulation in this process may have changed it
        self._maybe_rebuild()
        previous = self.state
        h = self.dt if dt is None else float(dt)
        self._shift_scale = h / self.dt
        shift_now = self.shifting is not None and (self.step_count + 1) % getattr(self.shifting, "every", 1) == 0
        if shift_now and isinstance(self.integrator, SymplecticVerlet):
            # shifted after the drift, before the step's last evaluation: that evaluation is
            # then at the final positions and serves as the next step's first kick (2 RHS per
            # step; reusing an evaluation from before a shift instead raised Taylor-Green's
            # L1 error at t = 2 from 0.0200 to 0.0272, res 40)
            self.state = self.integrator.step(self.derivatives, self.state, h, self._integrator_cache,
                                              adjust=self._timed_shift)
        else:
            self.state = self.integrator.step(self.derivatives, self.state, h, self._integrator_cache)
            if shift_now:
                self._timed_shift(self.state)
                self._integrator_cache.clear()  # the cached derivatives belong to unshifted positions
        self.step_count += 1
        # whole steps: no round-off accumulation over long runs
        self.time = self.step_count * self.dt if dt is None else self.time + h
        if self.thread_tuner is not None:
            self.threads = self.thread_tuner.record(time.perf_counter() - t_start)
        try:
            self.check()
        except SimulationUnstable:
            self.last_good_state = previous
            raise

    def output_plan(self, t_end, n_outputs):
        """The steps of a run to ``t_end`` with ``n_outputs`` output intervals, from ``self.dt``
        alone (docs/output_timing.md): ``(n_full, last_dt, output_steps)``. The run takes
        ``n_full`` steps of ``dt`` and, when ``t_end`` is not a whole number of steps, one last
        partial step of ``last_dt < dt`` that ends at ``t_end`` exactly; it is the same for
        every ``n_outputs``. Output ``k`` (requested at ``k t_end / n_outputs``) is taken at the
        step end nearest that time (``output_steps[k]``, a step index; the last is ``t_end``);
        the recorded time is that step's. Refuses, before any work, output intervals shorter
        than ``dt`` (two outputs would share a step) and more than ``MAX_RUN_STEPS`` steps."""
        import numbers

        t_end = _real("t_end", t_end, "a finite end time > 0")
        if not t_end > 0:
            raise ValueError(f"t_end: must be finite and > 0, got {t_end!r}")
        if isinstance(n_outputs, (bool, np.bool_)) or not isinstance(n_outputs, numbers.Integral) or n_outputs < 1:
            raise ValueError(f"n_outputs: expected an integer >= 1 (output intervals), got {n_outputs!r}")
        n_outputs = int(n_outputs)
        dt = self.dt
        ratio = t_end / dt
        if not ratio <= MAX_RUN_STEPS:
            raise ValueError(f"dt: {dt:.3g} needs {ratio:.3g} steps to reach t_end {t_end:g}, more than the "
                             f"{MAX_RUN_STEPS:,} steps Simulation.run accepts; raise dt or lower t_end")
        n_full = math.floor(ratio)
        last_dt = t_end - n_full * dt
        if last_dt <= SNAP_FRACTION * dt:  # t_end is a whole number of steps up to round-off
            last_dt = 0.0
        n_steps = n_full + (1 if last_dt > 0.0 else 0)
        if n_steps < 1:  # t_end within round-off of 0 steps: one partial step
            n_full, last_dt, n_steps = 0, t_end, 1

        def step_time(j):
            return t_end if j == n_steps else j * dt

        steps = [0]
        for k in range(1, n_outputs):
            target = k * t_end / n_outputs
            j = min(math.floor(target / dt), n_steps)
            if j + 1 <= n_steps and abs(step_time(j + 1) - target) < abs(target - step_time(j)):
                j += 1  # the nearer step end (ties: the earlier one)
            steps.append(j)
        steps.append(n_steps)
        if any(b <= a for a, b in zip(steps, steps[1:])):
            most = max(1, math.floor(ratio * (1 + 1e-9)))
            raise ValueError(f"n_outputs: {n_outputs} outputs over t_end {t_end:g} are {t_end / n_outputs:.3g} "
                             f"apart, less than the time step {dt:.3g}; at most {most} (outputs never change "
                             f"the time step)")
        return n_full, last_dt, steps

    def run(self, t_end, n_outputs=50, observer=None, progress=None, checkpoint=None):
        """Step to ``t_end``; record diagnostics (and ``observer(sim) -> dict``) at time 0 and at
        the ``n_outputs`` step ends nearest the equally spaced times ``k t_end / n_outputs``
        (``output_plan``; the last is ``t_end`` exactly). The time step is ``self.dt`` (physics
        and CFL only): asking for more or fewer outputs never changes the trajectory. With
        ``checkpoint`` (a path), the state is saved at every output and a run finding that file
        resumes from it bit for bit. Returns ``(times, records)``, ``times`` the recorded ones."""
        import os

        n_full, last_dt, output_steps = self.output_plan(t_end, n_outputs)
        t_end = float(t_end)
        n_steps = output_steps[-1]
        at_output = set(output_steps[1:])
        plan = {"t_end": t_end, "n_outputs": int(n_outputs)}
        records = []
        times = []
        # kept on the object so that a caller catching SimulationUnstable has the series so far
        self.partial_times, self.partial_records = times, records

        def record():
            r = self.diagnostics()
            if observer is not None:
                r.update(observer(self))
            records.append(r)
            times.append(self.time)

        if checkpoint is not None and os.path.exists(checkpoint):
            extra = self.load_checkpoint(checkpoint)
            made = extra.get("plan")
            if made is not None and made != plan:
                raise ValueError(f"checkpoint {checkpoint}: made by a run to t_end {made['t_end']:g} with "
                                 f"{made['n_outputs']} outputs, not t_end {t_end:g} with {int(n_outputs)}")
            times.extend(extra["times"])
            records.extend(extra["records"])
        else:
            record()
        t0 = time.perf_counter()
        for s in range(self.step_count, n_steps):
            if s < n_full:
                self.step()
            else:  # the last, partial step to t_end (the same whatever the outputs)
                self.step(last_dt)
            if s + 1 == n_steps:
                self.time = t_end  # not n_full dt + last_dt, which may differ in the last bit
            if s + 1 in at_output:
                record()
                if checkpoint is not None:
                    self.save_checkpoint(checkpoint, {"times": list(times), "records": list(records),
                                                      "plan": plan})
            if progress is not None:
                progress(s + 1, n_steps, self.time)
        self.wall_time = time.perf_counter() - t0
        self.n_steps = n_steps
        return np.array(times), records
