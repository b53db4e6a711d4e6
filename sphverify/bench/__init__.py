"""Benchmarks (``make bench``), apart from the verification pipeline: they time the solver and
compare it, and nothing in the pipeline imports them.

- ``sphverify.bench.goals``: the performance goals table (neighbour share, diffusion cost,
  thread ratios, cold start);
- ``sphverify.bench.throughput``: cost per neighbour pair and particle-steps per second;
- ``sphverify.bench.workprecision``: error against run time with the Pareto front
  (``sphverify workprecision``; the front itself is ``sphverify.frontier``);
- ``sphverify.bench.physics_cost``: the cost of switched-off physics (``--physics-cost``);
- ``sphverify.bench.peer``: the equal-error comparison against PySPH.

Each is run as ``python -m sphverify.bench.<name>`` (the Makefile's ``bench`` target).
"""
