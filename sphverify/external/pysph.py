"""PySPH through the battery: its own examples run in its venv, their output folders read by
its own loader and scored by the case's metrics (docs/external_codes.md).

* ``convert_folder(folder)``: a PySPH output folder as a ``ParticleRun`` (PySPH's
  ``pysph.solver.utils.load`` in the venv of ``sphverify.bench.peer``, which installs PySPH 1.0b2);
* ``run_example(case, scheme, resolution, ...)``: PySPH's ``taylor_green`` or
  ``elliptical_drop`` example with its own defaults but for the given scheme, ``--nx``, Re, final
  time and output frequency, one thread; its "Run took" is the run's cost;
* ``run_and_score(options)``: both, then ``sphverify.external.score.score``: a run dataset in
  the layout of ``sphverify run``, as a study's ``runner = "pysph"`` runs need.

PySPH's Taylor-Green is our case's (L = U = 1, the same signs; c0 = 10 U: Mach 0.1); its
elliptical drop is Monaghan's at R = 1 m, A0 = 100 1/s, c0 = 1400 m/s (Mach 1/14), time scale
1/A0 = 0.01 s.
"""
from __future__ import annotations

import json
import math
import re
import shlex
import subprocess
import tempfile
import time
from pathlib import Path


from sphverify.config import ConfigError, Option
from sphverify.external.format import ParticleFormatError, ParticleRun  # noqa: F401
from sphverify.external.pysph_env import _env, _venv_python as _python, convert_folder, peer_venv  # noqa: F401

RUN = ("import sys, importlib\nmodule, cls = sys.argv[1], sys.argv[2]\n"
       "getattr(importlib.import_module(module), cls)().run(sys.argv[3:])\n")

# case -> PySPH example module, class, its fixed h/dx (None: an option), kernel, the schemes it offers
EXAMPLES = {
    "taylor-green": dict(module="pysph.examples.taylor_green", cls="TaylorGreen", hdx=None, kernel="quintic-spline",
                         schemes=("edac", "tvf", "wcsph", "iisph", "crksph", "gtvf"), time_scale=1.0,
                         mach=0.1),
    "elliptical-drop": dict(module="pysph.examples.elliptical_drop", cls="EllipticalDrop", hdx=1.3,
                            kernel="gaussian", schemes=("wcsph", "iisph"), time_scale=0.01, mach=100.0 / 1400.0),
}
# the options a study's runs of PySPH accept (scheme by PySPH's names)
RUNNER_OPTIONS = (
    Option("resolution", 40, int, "PySPH's --nx: particles per unit length (L or R)", low=8, high=1000),
    Option("hdx", 1.0, float, "PySPH's --hdx (Taylor-Green; the elliptical drop fixes 1.3)", low=0.5, high=4.0),
    Option("t_end", None, float, "final time in the case's units", low=0.0, high=1e4, low_open=True),
    Option("n_outputs", 10, int, "outputs after t = 0 (PySPH's --pfreq from its time step; it always writes the "
           "final time)", low=1, high=10000),
)


def _fixed_dt(case: str, resolution: int, hdx: float, re_: float) -> float:
    """The example's time step (read from its source): Taylor-Green min(0.25 h/(c0 + U),
    0.125 h^2/nu), c0 = 10; the elliptical drop's first step 0.25 h/(141 + c0), c0 = 1400 (in s)."""
    dx = 1.0 / resolution
    if case == "taylor-green":
        h = hdx * dx
        return min(0.25 * h / 11.0, 0.125 * h * h * re_, 0.25)
    return 0.25 * 1.3 * dx / (141.0 + 1400.0)


def run_example(case: str, scheme: str, resolution: int, t_end: float, outdir: Path, *, hdx=None, re_=None,
                n_outputs=10, venv=None) -> dict:
    """Run PySPH's example of ``case``; returns the cost record (solver and process seconds,
    its command). ``t_end`` in the case's units."""
    from sphverify.external.pysph_env import PeerError, ensure_peer

    spec = EXAMPLES[case]
    venv = Path(venv or peer_venv())
    ensure_peer(venv, log=lambda m: None)
    tf = t_end * spec["time_scale"]
    hdx = spec["hdx"] if spec["hdx"] is not None else (hdx or 1.0)
    dt = _fixed_dt(case, resolution, hdx, re_ or 100.0)
    pfreq = max(1, int(round(tf / dt / n_outputs)))
    args = ["--scheme", scheme, "--nx", str(resolution), "--tf", repr(tf), "--pfreq", str(pfreq), "--no-openmp"]
    if case == "taylor-green":
        args += ["--re", repr(re_), "--hdx", repr(hdx)]
    cmd = [_python(venv), "-c", RUN, spec["module"], spec["cls"], *args, "-d", str(Path(outdir).absolute())]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(venv))
    process_s = time.perf_counter() - t0
    if r.returncode != 0:
        last = (r.stderr or "").strip().splitlines()
        raise PeerError(f"PySPH {case} {scheme} nx {resolution} failed (exit {r.returncode}): "
                        f"{last[-1] if last else 'no message'}")
    text = r.stdout + "".join(p.read_text(errors="replace") for p in Path(outdir).glob("*.log"))
    took = re.findall(r"Run took:\s*([0-9.eE+-]+)\s*secs", text)
    return {"run_time_s": float(took[-1]) if took else math.nan, "process_time_s": process_s, "hdx": hdx,
            "compiled": "Compiling code" in text,
            "code_command": shlex.join(["python", "-m", spec["module"], *args])}


def run_and_score(case_name: str, options: dict, work: Path | None = None, venv=None):
    """PySPH's example of ``case_name`` at ``options`` (scheme, resolution, hdx, t_end,
    n_outputs and the case's parameters), converted and scored: a run dataset."""
    from sphverify.cases import load_case
    from sphverify.external.score import score

    if case_name not in EXAMPLES:
        raise ConfigError(f"runner pysph: no PySPH example for case {case_name}; available: {', '.join(EXAMPLES)}")
    spec = EXAMPLES[case_name]
    case = load_case(case_name)
    scheme = str(options["scheme"])
    t_end = float(options.get("t_end") or case.default_t_end)
    re_ = options.get("re", 100.0) if case_name == "taylor-green" else None
    work = Path(work or Path(".cache/peer/work"))
    work.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"pysph-{case_name}-{scheme}-", dir=work) as outdir:
        cost = run_example(case_name, scheme, int(options["resolution"]), t_end, Path(outdir),
                           hdx=options.get("hdx"), re_=re_, n_outputs=int(options.get("n_outputs", 10)), venv=venv)
        run = convert_folder(Path(outdir), venv=venv)
    run.attrs.update(case=case_name, scheme=scheme, resolution=int(options["resolution"]), hdx=cost["hdx"],
                     kernel=spec["kernel"], integrator="PySPH's", run_time_s=cost["run_time_s"],
                     process_time_s=cost["process_time_s"], code_command=cost["code_command"],
                     time_scale=spec["time_scale"], converted_from="PySPH output folder, pysph.solver.utils.load",
                     pysph_compiled=int(cost["compiled"]))
    if case_name == "taylor-green":
        run.attrs.update(re=float(re_), mach=spec["mach"])
    else:
        run.attrs.update(mach=spec["mach"])
    cli = {k: v for k, v in options.items() if k in {o.name for o in case.parameters} and k not in run.attrs}
    ds = score(run, case, cli)
    ds.attrs["scored_input"] = f"PySPH {spec['module']} ({cost['code_command']})"
    return ds


def runner_parameters(case) -> tuple:
    """The options of a study of ``case`` run by PySPH: PySPH's scheme names, the runner's
    options, the case's parameters (``scheme`` shadows our scheme option)."""
    spec = EXAMPLES.get(case.name)
    if spec is None:
        raise ConfigError(f"runner = \"pysph\": no PySPH example for case {case.name}; available: "
                          f"{', '.join(EXAMPLES)}")
    scheme = Option("scheme", spec["schemes"][0], str, "PySPH's scheme", choices=spec["schemes"])
    return (scheme, *RUNNER_OPTIONS, *_case_parameters(case))


def _case_parameters(case) -> tuple:
    """The case's own parameters (a runner study's case keeps them in ``base_parameters``)."""
    return tuple(getattr(case, "base_parameters", case.parameters))


def external_config(case, options: dict) -> dict:
    """The resolved configuration of a PySPH run of a study (what its run file records and a
    rerun compares), every option checked."""
    params = {o.name: o for o in runner_parameters(case)}
    unknown = sorted(set(options) - set(params) - {"threads"})
    if unknown:
        raise ConfigError(f"unknown option(s) {', '.join(unknown)} for a PySPH run; known: {', '.join(sorted(params))}")
    values = {name: (o.default if options.get(name) is None else o.check(options[name])) for name, o in params.items()}
    if values["t_end"] is None:
        values["t_end"] = float(case.default_t_end)
    spec = EXAMPLES[case.name]
    if spec["hdx"] is not None:
        values["hdx"] = spec["hdx"]
    case_params = {o.name: values.pop(o.name) for o in _case_parameters(case)}
    if "mach" in case_params:  # the example fixes its speed of sound
        if options.get("mach") is not None and not math.isclose(float(options["mach"]), spec["mach"]):
            raise ConfigError(f"mach: {options['mach']!r}, but PySPH's {case.name} example fixes Mach {spec['mach']:.4g} "
                              "(its c0); leave mach out")
        case_params["mach"] = spec["mach"]
    return {"case": case.name, "code": "PySPH", "runner": "pysph", "kernel": spec["kernel"], **values,
            "case_params": case_params}


def execute_external(task: dict):
    """A study's PySPH run (``task`` as ``sphverify.sweep.executors.execute_run`` gets it)."""
    from sphverify.cases import load_case

    case = load_case(task["case"])
    resolved = external_config(case, task["options"])
    flat = {**{k: v for k, v in resolved.items() if k != "case_params"}, **resolved["case_params"]}
    ds = run_and_score(case.name, flat)
    ds.attrs["scored_config"] = ds.attrs["config"]
    ds.attrs["config"] = json.dumps(resolved, sort_keys=True)
    return ds
