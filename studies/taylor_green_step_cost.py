"""Time loop cost per step of the corrected scheme against scheme 5 (docs/corrected_scheme.md §5.2):
``python studies/taylor_green_step_cost.py [resolution]``; 60 steps after 3 warm ones, one thread."""
import sys
import time

from sphverify.cases import load_case
from sphverify.config import RunConfig
from sphverify.runner import build_simulation
case = load_case("taylor-green")
common = dict(kernel="quintic-spline", hdx=1.2, resolution=int(sys.argv[1]) if len(sys.argv) > 1 else 50, threads=1)
configs = {
    "scheme 5 + MG + Antuono + delta+": dict(scheme="5", viscosity="mg", diffusion="antuono", shifting="delta-plus"),
    "corrected, first configuration": dict(scheme="corrected", viscosity="corrected", shifting="ipst"),
    "corrected + Antuono": dict(scheme="corrected", viscosity="corrected", shifting="ipst", diffusion="antuono"),
    "current (+ Antuono + order-4 Laplacian)": dict(scheme="corrected", viscosity="corrected", shifting="ipst", diffusion="antuono", laplacian_order=4),
    "current + Taylor order 2": dict(scheme="corrected", viscosity="corrected", shifting="ipst", diffusion="antuono", laplacian_order=4, shift_taylor_order=2),
}

for name, kw in configs.items():
    sim = build_simulation(case, RunConfig.build(case, **common, **kw))
    for _ in range(3):
        sim.step()
    n = 60
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step()
    print(f"{name}: {1000 * (time.perf_counter() - t0) / n:.1f} ms/step", flush=True)
