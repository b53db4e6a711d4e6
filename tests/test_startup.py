"""A single run hides dask from its process (start-up cost): xarray then works without it."""
import subprocess
import sys

CODE = """
import sys
from sphverify.startup import skip_dask_in_this_process
assert skip_dask_in_this_process()
import numpy as np, xarray as xr
from sphverify.io import read_dataset, write_dataset
ds = xr.Dataset({"e": ("time", np.arange(3.0))}, coords={"time": np.arange(3.0)})
write_dataset(ds, sys.argv[1])
back = read_dataset(sys.argv[1])
assert np.array_equal(back.e.values, [0.0, 1.0, 2.0])
assert not [m for m in sys.modules if m.startswith(("dask.", "distributed")) and sys.modules[m] is not None]
assert not skip_dask_in_this_process()  # idempotent: xarray is imported now
print("ok")
"""


def test_a_run_process_writes_and_reads_datasets_without_importing_dask(tmp_path):
    out = subprocess.run([sys.executable, "-c", CODE, str(tmp_path / "d.nc")], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]
