"""PySPH, installed for the cross-code comparisons: a venv with a pinned build set, reused while
its stamp matches (``ensure_peer``), and the environment its runs get. Shared by the PySPH
runner and reader (``sphverify.external.pysph``) and the equal-error benchmark
(``sphverify.bench.peer``)."""
from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from sphverify.external.format import ParticleFormatError, ParticleRun

PYSPH_VERSION = "1.0b2"
# The set that builds PySPH 1.0b2 here (Python 3.11, measured 2026-12-16). PySPH 1.0b2's own
# pyproject asks for numpy>=2 at build time and builds with Cython 3, so the older
# "cython<3, numpy<2" recipe for PySPH 1.0a6 does not apply; these are the versions pip
# resolved for its isolated build, pinned so that the build is repeatable, installed first and
# then PySPH with --no-build-isolation --no-deps (the build and the run use the same numpy).
# compyle and cyarray are PySPH's code generator and typed arrays; mako, Beaker, pytools are
# compyle's; cyarray's generator runs during PySPH's build.
PEER_PINS = (
    "setuptools==84.2.1",
    "wheel==0.48.0",
    "packaging==26.4",
    "Cython==3.3.2",
    "numpy==2.4.6",
    "mako==1.4.3",
    "MarkupSafe==3.0.4",
    "Beaker==1.14.1",
    "pytools==2026.1.1",
    "platformdirs==4.15.0",
    "siphash24==1.9",
    "typing-extensions==4.16.0",
    "cyarray==1.2",
    "compyle==0.9.1",
)
STAMP = "sphverify-peer-stamp.json"
DEFAULT_VENV = Path(".cache/peer/venv")


class PeerError(Exception):
    """A step of the benchmark that failed (one line, with where to look)."""


def _python(venv: Path) -> Path:
    return venv / "bin" / "python"


def _stamp_wanted() -> dict:
    return {"pysph": PYSPH_VERSION, "pins": list(PEER_PINS),
            "python": ".".join(map(str, sys.version_info[:2]))}


def peer_ready(venv: Path) -> bool:
    stamp = venv / STAMP
    try:
        if json.loads(stamp.read_text()) != _stamp_wanted():
            return False
    except (OSError, ValueError):
        return False
    probe = subprocess.run([str(_python(venv)), "-c", "import pysph.examples.taylor_green"],
                           capture_output=True, env=_peer_env(venv), timeout=300)
    return probe.returncode == 0


def ensure_peer(venv: Path, log=print) -> str:
    """A working PySPH venv at ``venv`` (reused when its stamp matches); returns its version."""
    venv = venv.absolute()
    if peer_ready(venv):
        return PYSPH_VERSION
    venv.parent.mkdir(parents=True, exist_ok=True)
    install_log = venv.parent / "install.log"
    log(f"installing PySPH {PYSPH_VERSION} into {venv} (a few minutes: Cython build); log {install_log}")
    (venv / STAMP).unlink(missing_ok=True)
    steps = [
        ("creating the venv", [sys.executable, "-m", "venv", "--clear", str(venv)]),
        ("installing the pinned build set", [str(_python(venv)), "-m", "pip", "install", "--disable-pip-version-check",
                                             *PEER_PINS]),
        (f"building pysph=={PYSPH_VERSION}", [str(_python(venv)), "-m", "pip", "install", "--disable-pip-version-check",
                                              "--no-build-isolation", "--no-deps", "--no-cache-dir",
                                              f"pysph=={PYSPH_VERSION}"]),
    ]
    with open(install_log, "w") as fh:
        for what, cmd in steps:
            fh.write(f"$ {shlex.join(cmd)}\n")
            fh.flush()
            r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=_install_env())
            if r.returncode != 0:
                raise PeerError(f"{what} failed (exit {r.returncode}; {_pip_reason(install_log)}); see {install_log}")
    if subprocess.run([str(_python(venv)), "-c", "import pysph.examples.taylor_green"], capture_output=True,
                      env=_peer_env(venv)).returncode != 0:
        raise PeerError(f"PySPH {PYSPH_VERSION} installed but its Taylor-Green example does not import; "
                        f"see {install_log}")
    (venv / STAMP).write_text(json.dumps(_stamp_wanted()))
    return PYSPH_VERSION


def _install_env():
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env.pop("VIRTUAL_ENV", None)
    return env


def _pip_reason(install_log: Path) -> str:
    """The most telling line of a failed pip run (no registry, missing version, build error)."""
    try:
        lines = [ln.strip() for ln in install_log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "no log"
    network = ("Failed to establish", "Network is unreachable", "Temporary failure in name resolution",
               "Could not find a version", "No matching distribution")
    for pattern in (*network, "ERROR:", "error:"):
        for ln in lines:
            if pattern in ln:
                return ("no registry access, or the pinned version is not on it? " if pattern in network
                        else "") + ln[:200]
    return lines[-1][:200] if lines else "empty log"


def _peer_env(venv: Path):
    env = _install_env()
    home = venv.absolute() / "home"
    home.mkdir(parents=True, exist_ok=True)
    env.update(HOME=str(home), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


# --------------------------------------------------------------------------------------------
# PySPH's output read by PySPH's own loader, in its venv

CONVERT = r"""
import json, re, sys, numpy as np
from pathlib import Path
import pysph
from pysph.solver.utils import load
folder, out = Path(sys.argv[1]), sys.argv[2]
files = [p for p in folder.iterdir() if re.search(r"_(\d+)\.(npz|hdf5|h5)$", p.name)]
files.sort(key=lambda p: int(re.search(r"_(\d+)\.(npz|hdf5|h5)$", p.name).group(1)))
names = ("x", "y", "u", "v", "p", "rho", "m")
frames, times, counts, dts = {k: [] for k in names}, [], [], []
for f in files:
    d = load(str(f))
    arrays = d["arrays"]
    a = arrays["fluid"] if "fluid" in arrays else next(iter(arrays.values()))
    for k in names:
        if k in a.properties:
            frames[k].append(np.array(a.get(k), dtype=float, copy=True))
    sd = d["solver_data"]
    times.append(float(sd["t"])); counts.append(int(sd.get("count", -1))); dts.append(float(sd.get("dt", "nan")))
np.savez(out, times=np.array(times), counts=np.array(counts), dts=np.array(dts),
         version=np.array(pysph.__version__), files=np.array([p.name for p in files]),
         **{k: np.stack(v) for k, v in frames.items() if len(v) == len(files) and v})
"""


def peer_venv() -> Path:
    return DEFAULT_VENV


def _venv_python(venv) -> str:
    return str(Path(venv).absolute() / "bin" / "python")


def _env(venv):
    return _peer_env(Path(venv).absolute())


def convert_folder(folder: Path, venv=None) -> ParticleRun:
    """A PySPH output folder as a ParticleRun: PySPH's own loader in its venv (installed on
    first use by ``ensure_peer``)."""
    venv = Path(venv or peer_venv())
    ensure_peer(venv, log=lambda m: None)
    with tempfile.TemporaryDirectory(prefix="sphverify-pysph-") as tmp:
        out = Path(tmp) / "frames.npz"
        r = subprocess.run([_venv_python(venv), "-c", CONVERT, str(Path(folder).absolute()), str(out)],
                           capture_output=True, text=True, env=_env(venv))
        if r.returncode != 0:
            last = (r.stderr or "").strip().splitlines()
            raise ParticleFormatError(f"{folder}: PySPH's loader failed: {last[-1] if last else 'no message'}")
        with np.load(out) as z:
            data = {k: z[k] for k in z.files}
    if data["times"].size == 0:
        raise ParticleFormatError(f"{folder}: no PySPH output files (<name>_<step>.npz or .hdf5)")
    fields = {k: data[k] for k in ("x", "y", "u", "v", "p", "rho", "m") if k in data}
    # who wrote the files (the code unless the command line says otherwise: PySPH's dump
    # can hold any code's particles)
    attrs = {"writer_code_name": "PySPH", "writer_code_version": str(data["version"]), "input_format": "pysph",
             "n_steps": int(data["counts"][-1]), "dt": float(data["dts"][-1])}
    return ParticleRun(times=data["times"], fields=fields, attrs=attrs, source=str(folder))
