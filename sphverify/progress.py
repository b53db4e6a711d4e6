"""Progress of runs and long commands: a terminal bar (steps, simulated time, time left), plain
lines with an estimate when the output is not a terminal, a sweep's line per run, a report's line per
section."""
from __future__ import annotations

import sys
import time


class ProgressBar:
    """Progress of one run: on a terminal a bar redrawn in place; elsewhere (make, a log file) a
    plain line at most every ``plain_interval`` seconds, so that a long run is not silent::

        taylor-green: 45 % (t = 0.45), 20 s so far, about 25 s left
    """

    def __init__(self, label: str = "", stream=None, enabled: bool | None = None, min_interval: float = 0.2,
                 plain_interval: float = 15.0, clock=time.perf_counter):
        self.stream = stream or sys.stderr
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = True if enabled is None else enabled
        self.plain = not tty if enabled is None else False
        self.label = label
        self.min_interval = plain_interval if self.plain else min_interval
        self.clock = clock
        self.t0 = clock()
        self._last = self.t0

    def __call__(self, done: int, total: int, sim_time: float | None = None):
        if not self.enabled:
            return
        now = self.clock()
        if now - self._last < self.min_interval and not (done >= total and not self.plain):
            return
        self._last = now
        frac = done / max(total, 1)
        elapsed = now - self.t0
        left = elapsed / frac - elapsed if frac > 0 else float("nan")
        t = f" t={sim_time:.4g}" if sim_time is not None else ""
        if self.plain:
            if done >= total:
                return  # the command prints its result
            self.stream.write(f"{self.label}: {100 * frac:.0f} %" + (f" (t = {sim_time:.4g})" if sim_time is not None
                                                                     else "")
                              + f", {elapsed:.0f} s so far" + (f", about {left:.0f} s left" if left == left else "")
                              + "\n")
            self.stream.flush()
            return
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r{self.label} [{bar:<30}] {done}/{total}{t} elapsed {elapsed:.1f}s left {left:.1f}s ")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


# What an interrupted command keeps (the CLI prints these on Ctrl-C / SIGTERM); commands
# replace the notes as their state changes.
_KEPT: dict = {}


def note_kept(message: str, key: str = "main"):
    _KEPT[key] = message


def clear_kept():
    _KEPT.clear()


def kept() -> list[str]:
    return list(_KEPT.values())


class SweepProgress:
    """One line per finished run of a sweep, written (and flushed, so it shows under make and
    in logs) whether or not the stream is a terminal::

        sweep taylor_green: 12 runs, 2 already done, 10 to run
        [3/10] taylor-green__hdx-2.0__resolution-32  ok  4.1 s  velocity_error_l1=0.0123  (about 30 s left)
        sweep taylor_green: 10 ran (9 ok, 1 failed), 2 already done, 45.3 s

    The key metric is the study's ``[convergence]`` metric (its last value for a time series),
    none without one. ``enabled=False`` (``--quiet``) prints nothing."""

    def __init__(self, label: str, total: int, skipped: int = 0, metric: str | None = None, stream=None,
                 enabled: bool = True):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.label, self.total, self.skipped, self.metric = label, total, skipped, metric
        self.done = self.ok = 0
        self.t0 = time.perf_counter()
        self._write(f"{label}: {total + skipped} runs" + (f", {skipped} already done" if skipped else "")
                    + f", {total} to run")

    def _write(self, line: str):
        if self.enabled:
            self.stream.write(line + "\n")
            self.stream.flush()

    def _metric_text(self, ds) -> str:
        if not self.metric or self.metric not in getattr(ds, "data_vars", {}):
            return ""
        v = ds[self.metric].values
        try:
            value = float(v.reshape(-1)[-1]) if v.size else float("nan")
        except (TypeError, ValueError):
            return ""
        return f"  {self.metric}={value:.4g}"

    def run_done(self, name: str, ds):
        """Report one finished run (its dataset: status, wall_time_s, error attributes)."""
        self.done += 1
        status = str(ds.attrs.get("status", "error"))
        self.ok += status == "ok"
        wall = ds.attrs.get("wall_time_s")
        wall_text = f"  {float(wall):.1f} s" if wall is not None else ""
        why = ""
        if status != "ok":
            why = str(ds.attrs.get("error") or ds.attrs.get("failure") or "")
            why = f"  ({why[:100]}{'...' if len(why) > 100 else ''})" if why and why != "{}" else ""
        left = ""
        if self.done < self.total:  # the mean time per run so far, times the runs left
            elapsed = time.perf_counter() - self.t0
            left = f"  (about {elapsed / self.done * (self.total - self.done):.0f} s left)"
        self._write(f"[{self.done}/{self.total}] {name}  {status}{wall_text}{self._metric_text(ds)}{why}{left}")
        if self.done == self.total:
            failed = self.done - self.ok
            self._write(f"{self.label}: {self.done} ran ({self.ok} ok" + (f", {failed} failed" if failed else "")
                        + ")" + (f", {self.skipped} already done" if self.skipped else "")
                        + f", {time.perf_counter() - self.t0:.1f} s")


class StepProgress:
    """One flushed line per finished step of a long command whose steps have known relative
    costs (``weights``), with the time so far and an estimate of the time left (the elapsed
    time per unit of weight done, times the weight left)::

        report [3/9] study taylor_green done, 41 s so far, about 70 s left

    Written whether or not the stream is a terminal (so that it shows under make);
    ``enabled=False`` prints nothing."""

    def __init__(self, label: str, weights: dict, stream=None, enabled: bool = True, clock=time.perf_counter):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.label = label
        self.weights = {k: max(float(w), 1e-9) for k, w in weights.items()}
        self.total = sum(self.weights.values())
        self.clock = clock
        self.t0 = clock()
        self.done_weight = 0.0
        self.n_done = 0

    def estimate_left(self) -> float:
        """Seconds left at the rate so far (NaN before the first step)."""
        if self.done_weight <= 0:
            return float("nan")
        elapsed = self.clock() - self.t0
        return elapsed / self.done_weight * (self.total - self.done_weight)

    def step_done(self, name: str) -> str:
        self.n_done += 1
        self.done_weight += self.weights.get(name, 0.0)
        elapsed = self.clock() - self.t0
        left = self.estimate_left()
        line = (f"{self.label} [{self.n_done}/{len(self.weights)}] {name} done, {elapsed:.0f} s so far"
                + (f", about {left:.0f} s left" if self.n_done < len(self.weights) and left == left else ""))
        if self.enabled:
            self.stream.write(line + "\n")
            self.stream.flush()
        return line
