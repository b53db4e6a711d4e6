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


# --------------------------------------------------------------------------------------------
# one cache folder


def test_one_cache_folder_moved_by_the_environment(tmp_path, monkeypatch):
    from solver.cache_guard import cache_root, numba_cache_dir

    monkeypatch.setenv("SPHVERIFY_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert cache_root() == tmp_path / "c" and numba_cache_dir() == tmp_path / "c" / "numba"
    from solver.specialise import cache_dir
    from sphverify.references.taylor_green_compressible import references_dir

    assert cache_dir() == tmp_path / "c" / "generated" and references_dir() == tmp_path / "c" / "references"
    monkeypatch.delenv("SPHVERIFY_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path / "xdg" / "sphverify"  # the default of make and of the command


def test_numba_compiles_into_the_cache_folder(tmp_path):
    # a fresh process: the solver's functions keep their Numba cache in the toolkit's folder
    # (unless NUMBA_CACHE_DIR says otherwise), so make and the command by hand share it; other
    # code's cache stays where Numba puts it (next to its source)
    import os
    import subprocess
    import sys

    (tmp_path / "user_mod.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["SPHVERIFY_CACHE_DIR"] = str(tmp_path / "c")
    env["PYTHONPATH"] = f"{tmp_path}{os.pathsep}{env.get('PYTHONPATH', '')}"
    code = ("import solver, user_mod; from solver.integrators import _axpy_flat; "
            "print(_axpy_flat._cache._cache_path); print(user_mod.f._cache._cache_path)")
    run = dict(env=env, capture_output=True, text=True, check=True, cwd=tmp_path)
    ours, theirs = subprocess.run([sys.executable, "-c", code], **run).stdout.split()
    assert ours.startswith(str(tmp_path / "c" / "numba" / "solver_"))
    assert theirs == str(tmp_path / "__pycache__")
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    ours, _ = subprocess.run([sys.executable, "-c", code], **run).stdout.split()
    assert ours.startswith(str(tmp_path / "mine"))


def test_stale_generated_modules_and_their_numba_entries_are_pruned(tmp_path, monkeypatch):
    from solver.cache_guard import numba_cache_subdir
    from solver.specialise import prune_stale

    monkeypatch.setenv("SPHVERIFY_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    gen = tmp_path / "generated"
    gen.mkdir()
    nb = numba_cache_subdir(gen)
    nb.mkdir(parents=True)
    stale, current = "_sphv_rhstemplate_aaaaaaaa_0123456789abcdef", "_sphv_rhstemplate_bbbbbbbb_0123456789abcdef"
    for stem in (stale, current):
        (gen / f"{stem}.py").write_text("# generated\n")
        (nb / f"{stem}.rhs-10.py311.nbi").write_bytes(b"index")
        (nb / f"{stem}.rhs-10.py311.1.nbc").write_bytes(b"code")
    assert prune_stale(gen, "bbbbbbbb") == []  # written just now: another checkout may be using it
    import os
    import time

    day_ago = time.time() - 2 * 24 * 3600
    for p in gen.iterdir():
        os.utime(p, (day_ago, day_ago))
    removed = prune_stale(gen, "bbbbbbbb")
    assert len(removed) == 3 and all(stale in p.name for p in removed)
    assert sorted(p.name for p in nb.iterdir()) == sorted(f"{current}.rhs-10.py311{s}" for s in (".nbi", ".1.nbc"))
