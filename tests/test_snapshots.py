"""Particle snapshots: in the run dataset (xarray) and as VTK files ParaView reads (meshio)."""
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np
import xarray as xr

REPO = Path(__file__).resolve().parent.parent


def test_snapshots_are_written_for_xarray_and_paraview(tmp_path):
    out = tmp_path / "drop.nc"
    r = subprocess.run([sys.executable, "-m", "sphverify.cli", "run", "oscillating-drop", "--resolution", "10",
                        "--t-end", "0.5", "--n-outputs", "4", "--snapshots", "3", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(out)
    # the outputs' recorded times: the step nearest 0.25 (within half a step), t_end exactly
    assert ds.sizes["snapshot"] == 3 and np.allclose(ds.snapshot_time.values, [0.0, 0.25, 0.5], rtol=0,
                                                     atol=0.5 * ds.attrs["dt"])
    assert ds.snapshot_time.values[-1] == 0.5 and np.array_equal(ds.snapshot_time.values[1:2], ds.time.values[2:3])
    n = ds.attrs["n_particles"]
    assert ds.x.shape == (3, n)
    # t = 0 is the initial layout, in the original particle order: u = A0 x exactly
    assert np.allclose(ds.u.values[0], ds.x.values[0])
    # the free-surface flags mark the rim (about one ring of particles), not the bulk
    flagged = ds.free_surface.values[0].astype(bool)
    r0 = np.hypot(ds.x.values[0], ds.y.values[0])
    assert 0 < flagged.sum() < 0.5 * n and r0[flagged].min() > r0[~flagged].mean()
    vtus = sorted(tmp_path.glob("drop_*.vtu"))
    assert len(vtus) == 3
    mesh = meshio.read(vtus[-1])
    assert mesh.points.shape == (n, 3)
    assert np.allclose(mesh.point_data["pressure"], ds.pressure.values[-1])
