"""Thread policy: how many Numba threads one run gets. The only place that decides it.

``threads_for(n_particles, jobs=1)`` is

    1                                         below SERIAL_BELOW_PARTICLES particles
    min(cores // jobs, free cores, NUMBA_NUM_THREADS)   otherwise

where ``cores`` is the CPU affinity of this process and ``free cores`` (``jobs == 1`` only,
``measure_load=True``) the cores not used by *other* processes: ``cores - max(busy now,
load1 - 1)``, "busy now" from a 0.05 s sample of ``/proc/stat`` minus this process's own
CPU time, ``load1`` the 1-minute load average less one (this process); a core counts as free
when others use at most a quarter of it. The sample catches a steady competitor, the load
average a bursty one (another test suite between two of its tests). So
``jobs x threads`` never exceeds the cores, small runs take one thread, and a run on a
machine whose other work already fills a core does not start a second thread. The thread
count never changes a run's numbers (the pair loops are gathers: each particle's sums are
accumulated by one thread in a fixed order; tested bit for bit), only its wall time.

Measured on the 2-core development machine (``python -m sphverify.bench.throughput --crossover``;
Taylor-Green, scheme 5 + MG, RK4, h/dx 1.5; median wall time of one step, 1 vs 2 threads,
timed round-robin; 1-min load average 1.8-2.3, this process included):

    particles    256   576   1024  2304  4096  5041  10000  19881  40000
    quiet        0.80  1.11  1.63  1.58  1.53  1.62  1.70   1.72   1.85   (speed-up of 2 threads)
    1 busy proc  0.27  0.42  0.32  0.29  0.58  0.43  0.29   0.51   0.57

Quiet, two threads pay from about 600 particles and clearly (1.5x and more) from 1000; with
one competing CPU-bound process on the two cores, two threads are 1.7-3.7x *slower* at every
size (the parallel region waits for the thread that shares its core), and a 1600-particle
run measured 0.9 s on one thread against 16.1 s on two under other engineers' test suites.
Hence the threshold 1000 and the free-core check. The sample alone was not enough: in a
``make study`` under other engineers' test suites it saw a free core at the start of two
drop runs (1976 and 2828 particles), which then took 39 s and 32 s on two threads against
4 s and 3 s for their one-thread neighbours; the load average (2-4 then) refuses those.
"""
from __future__ import annotations

import math
import os
import time

# Idle OpenMP workers sleep instead of spinning (GNU libgomp spins up to 300,000 iterations
# after each parallel region by default; Intel's runtime 200 ms): a run that took one thread,
# or waits between steps, must not burn a core another process is using. Set before Numba
# loads its OpenMP threading layer (at the first parallel call); the user's own setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("KMP_BLOCKTIME", "0")

# below this many particles a run takes one thread (measured crossover: see the module docstring)
SERIAL_BELOW_PARTICLES = 1000
# a core counts as free when other processes use at most this fraction of it
FREE_CORE_SLACK = 0.25
LOAD_SAMPLE_S = 0.05
_LOAD_CACHE_S = 2.0
_last_sample: tuple[float, float] | None = None  # (monotonic time, busy cores of others)


def available_cores() -> int:
    """Cores this process may use (the affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _cpu_ticks():
    """(busy, total) jiffies of all CPUs from /proc/stat; None where there is no /proc."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu":
        return None
    v = [int(x) for x in fields[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0)  # idle + iowait
    total = sum(v[:8])  # guest time is already counted in user
    return total - idle, total


def busy_cores_of_others(sample_s: float = LOAD_SAMPLE_S) -> float:
    """Cores' worth of CPU used by other processes over ``sample_s`` seconds: all CPU time
    (/proc/stat) minus this process's own (every thread of it). 0 where /proc is missing.
    A sample less than two seconds old is reused, so building many simulations in a row
    does not pay the sample each time."""
    global _last_sample
    now = time.monotonic()
    if _last_sample is not None and now - _last_sample[0] < _LOAD_CACHE_S:
        return _last_sample[1]
    a = _cpu_ticks()
    if a is None:
        return 0.0
    own0, t0 = time.process_time(), time.monotonic()
    time.sleep(sample_s)
    b = _cpu_ticks()
    own1, t1 = time.process_time(), time.monotonic()
    if b is None or b[1] <= a[1]:
        return 0.0
    ncpu = os.cpu_count() or 1
    elapsed = t1 - t0
    busy = (b[0] - a[0]) / (b[1] - a[1]) * ncpu  # cores' worth of all processes
    busy = max(0.0, busy - (own1 - own0) / elapsed)
    _last_sample = (t1, busy)
    return busy


def _load_of_others() -> float:
    """1-minute load average less this process (at most one busy thread of it); 0 without one."""
    try:
        return max(0.0, os.getloadavg()[0] - 1.0)
    except (AttributeError, OSError):
        return 0.0


def threads_for(n_particles: int, jobs: int = 1, cores: int | None = None, measure_load: bool = True,
                max_threads: int | None = None) -> int:
    """Numba threads for one run of ``n_particles`` particles when ``jobs`` runs share the
    machine (module docstring). ``cores`` defaults to the affinity mask, ``max_threads`` to
    Numba's pool size; the load is sampled only for a run big enough to take threads and
    only when it is the only job (with several jobs their share ``cores // jobs`` is the cap)."""
    if n_particles < SERIAL_BELOW_PARTICLES:
        return 1
    if max_threads is None:
        import numba

        max_threads = numba.config.NUMBA_NUM_THREADS
    cores = available_cores() if cores is None else int(cores)
    share = cores // max(1, int(jobs))
    if share >= 2 and jobs == 1 and measure_load:
        free = cores - max(busy_cores_of_others(), _load_of_others())
        share = min(share, int(math.floor(free + FREE_CORE_SLACK)))
    return max(1, min(share, int(max_threads)))


class ThreadTuner:
    """Picks, during a run, the thread count whose steps are fastest *now*: the only policy
    that stays safe when the load changes under a run (another process starts on the shared
    cores, where two threads can be several times slower than one).

    The run is cut in epochs of about ``EPOCH_S`` seconds (at least ``MIN_EPOCH_STEPS``
    steps). Each epoch's mean step time is the current count's estimate; after
    ``probe_interval`` epochs the other count runs a probe of an eighth of an epoch, and the faster
    (by more than ``SWITCH_MARGIN``) is kept. A probe that loses doubles the interval (up to
    ``MAX_PROBE_INTERVAL`` epochs), so on a steady machine the losing count costs at most
    ``log2`` of the run's epochs; a probe that wins resets it, and so does an epoch 30 % slower
    than the one before (the load changed: the other count is probed at once). The first step (compilation,
    cache loading) is not timed. The thread count never changes a run's numbers (the pair
    loops are gathers), only its wall time.
    """

    EPOCH_S = 0.25
    MIN_EPOCH_STEPS = 2
    SWITCH_MARGIN = 0.05
    SLOWDOWN = 1.3  # an epoch this much slower than the last one triggers a probe at once
    FIRST_PROBE_INTERVAL = 2
    MAX_PROBE_INTERVAL = 128

    def __init__(self, start: int, other: int):
        if start == other or min(start, other) < 1:
            raise ValueError(f"ThreadTuner: need two different thread counts >= 1, got {start}, {other}")
        self.current = int(start)
        self.other = int(other)
        self.estimate = {}  # thread count -> seconds per step of its latest epoch
        self.steps_at = {self.current: 0, self.other: 0}
        self.probe_interval = self.FIRST_PROBE_INTERVAL
        self._epochs_since_probe = 0
        self._probing = False
        self._epoch_steps = self.MIN_EPOCH_STEPS
        self._n = 0
        self._t = 0.0
        self._skipped_first = False
        self._last_epoch = None  # seconds per step of the last full epoch of the current count
        self.switches = 0

    def record(self, seconds: float) -> int:
        """Account one step's wall time; returns the thread count for the next step."""
        if not self._skipped_first:
            self._skipped_first = True
            return self.current
        self.steps_at[self.current] += 1
        self._n += 1
        self._t += seconds
        if self._n < self._epoch_steps:
            return self.current
        per_step = self._t / self._n
        self._epoch_steps = max(self.MIN_EPOCH_STEPS, int(self.EPOCH_S / max(per_step, 1e-9)))
        self._n, self._t = 0, 0.0
        self.estimate[self.current] = per_step
        if self._probing:  # a probe epoch of `current` (the challenger) just ended
            self._probing = False
            champion = self.other
            if per_step < (1.0 - self.SWITCH_MARGIN) * self.estimate[champion]:
                self.probe_interval = self.FIRST_PROBE_INTERVAL  # the challenger wins: keep it, probe soon
            else:
                self.probe_interval = min(2 * self.probe_interval, self.MAX_PROBE_INTERVAL)
                self.current, self.other = champion, self.current
            if self.current != champion:
                self.switches += 1
            self._epochs_since_probe = 0
            self._last_epoch = self.estimate[self.current]
            return self.current
        self._epochs_since_probe += 1
        previous = self._last_epoch
        self._last_epoch = per_step
        if previous is not None and per_step > self.SLOWDOWN * previous:
            # the load changed under the run (e.g. another process started): probe now,
            # not after a backed-off interval
            self.probe_interval = self.FIRST_PROBE_INTERVAL
            self._epochs_since_probe = self.probe_interval
        if self._epochs_since_probe >= self.probe_interval:
            self._probing = True
            self.current, self.other = self.other, self.current
            # a probe is an eighth of an epoch: enough steps to time, few at a count that may be
            # slow (a probe of a count 3x slower costs a quarter epoch)
            self._epoch_steps = max(self.MIN_EPOCH_STEPS, self._epoch_steps // 8)
        return self.current

    def summary(self) -> str:
        """e.g. "2 threads 812 steps, 1 thread 64 steps; 1 switch"."""
        parts = [f"{k} thread{'s' if k > 1 else ''} {v} steps"
                 for k, v in sorted(self.steps_at.items(), key=lambda kv: -kv[1])]
        return ", ".join(parts) + f"; {self.switches} switch{'es' if self.switches != 1 else ''}"
