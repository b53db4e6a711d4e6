"""``sphverify score INPUT --case NAME --out RUN.nc``: another code's particles judged by a
case's own metrics, into a run dataset with the layout of ``sphverify run``.

Order of work: read the input (``sphverify.external.readers``), check its structure, resolve
the case's parameters (file attributes and command-line options must agree), check its domain
and time range against the case, and only then compute. The case's ``metrics`` run unchanged
on a stand-in for the simulation (``ParticleFrame``: positions, velocities, masses, density,
volume, pressure of one output), so every number comes from the one formula a run of ours
uses.

A field the input lacks is never replaced by another quantity. To know which metrics need it,
the metrics are evaluated with the missing fields filled by two different random fields
(``probe_dependencies``): a metric whose value changes depends on the missing field and is left
out; the dataset's ``missing_metrics`` attribute says which field each one lacks. The run
diagnostics that need the code's own energy terms (internal energy of its equation of state,
dissipated energies and powers) are left out the same way (``CODE_TERMS``).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sphverify.config import RUN_OPTIONS, ConfigError, RunConfig
from sphverify.external.format import FIELDS, OPTIONAL_ATTRS, ParticleFormatError, ParticleRun, check_structure

CLI_NAME = "score"
# built-in cases whose metrics read only particle fields (no walls, no solver internals)
SCOREABLE = ("taylor-green", "elliptical-drop", "oscillating-drop")
# case parameters a scored run must state (file attribute or option): they set the exact solution
REQUIRED_PARAMETERS = {"taylor-green": ("re", "mach"), "oscillating-drop": ("a0", "omega", "re", "mach"),
                       "elliptical-drop": ()}
# the run diagnostics only the scored code can give: not in the particle format
CODE_TERMS = {
    "internal_energy": "the code's equation of state (internal energy e(rho))",
    "viscous_dissipated_energy": "the code's dissipated energies",
    "diffusion_dissipated_energy": "the code's dissipated energies",
    "viscous_power": "the code's viscous power",
    "diffusion_power": "the code's density-diffusion power",
    "energy_balance_residual": "the code's internal and dissipated energies (the energy budget)",
}
PROBED = ("u", "v", "rho", "V", "p", "m")  # the fields a metric may need besides the positions
CODE_ATTRS = ("code_name", "code_version", "scheme")


class ParticleFrame:
    """One output of a scored run as the case's ``metrics`` see a simulation: ``state.pos``,
    ``state.vel``, ``mass``, ``fields(state) -> (rho, volume, pressure)``, ``mu``, ``time``."""

    def __init__(self, pos, vel, rho, volume, pressure, mass, mu, t):
        self.state = SimpleNamespace(pos=pos, vel=vel)
        self.mass, self.mu, self.time, self.n = mass, mu, float(t), len(pos)
        self._fields = (rho, volume, pressure)

    def fields(self, _state=None):
        return self._fields


def particle_diagnostics(frame: ParticleFrame, body_force=None) -> dict:
    """The run diagnostics of ``Simulation.diagnostics`` that particle fields give (energies
    and momenta of the particles; ``tests/test_score.py`` checks them against a run of ours)."""
    from solver import CentralForce, Gravity

    pos, vel, m = frame.state.pos, frame.state.vel, frame.mass
    rho = frame.fields()[0]
    speed2 = np.einsum("ij,ij->i", vel, vel)
    if isinstance(body_force, Gravity):
        ep = float(np.sum(m * body_force.g * pos[:, 1]))
    elif isinstance(body_force, CentralForce):
        ep = float(np.sum(0.5 * m * body_force.omega**2 * np.einsum("ij,ij->i", pos, pos)))
    else:
        ep = 0.0
    return {"kinetic_energy": 0.5 * float(np.sum(m * speed2)), "potential_energy": ep,
            "linear_momentum_x": float(np.sum(m * vel[:, 0])), "linear_momentum_y": float(np.sum(m * vel[:, 1])),
            "angular_momentum": float(np.sum(m * (pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]))),
            "max_speed": float(np.sqrt(np.max(speed2))), "min_density": float(rho.min()),
            "max_density": float(rho.max())}


# --------------------------------------------------------------------------------------------
# Parameters, domain and time range: checked before any metric


def resolve_config(run: ParticleRun, case, cli: dict) -> RunConfig:
    """The configuration the case's metrics see: the run's place (resolution, h/dx, t_end,
    outputs) and the case's parameters, from the file's attributes and the command line
    (which must agree where both give one). The solver options that describe our own solver
    keep their defaults; the dataset records the scored code's labels instead (``scored_config``)."""
    attrs = run.attrs
    where = run.source or "input"
    values = {}
    for o in (*case.parameters, *(o for o in RUN_OPTIONS if o.name in ("resolution", "hdx"))):
        flag = "--" + o.name.replace("_", "-")
        have_file, have_cli = o.name in attrs, cli.get(o.name) is not None
        file_v = _checked(o, attrs[o.name], f"{where}: attribute {o.name}") if have_file else None
        cli_v = _checked(o, cli[o.name], flag) if have_cli else None
        if have_file and have_cli and file_v != cli_v:
            raise ParticleFormatError(f"{flag}: {cli_v!r} differs from the input's attribute {o.name} = {file_v!r}")
        if have_file or have_cli:
            values[o.name] = cli_v if have_cli else file_v
    if case.name == "taylor-green" and "reference" not in values:
        # the weakly-compressible reference is our linear-EOS flow: asked for, not assumed
        values["reference"] = "none"
    need = [*REQUIRED_PARAMETERS.get(case.name, ()), "resolution"]
    if case.name == "taylor-green" and values.get("reference", "weakly-compressible") == "none":
        need.remove("mach")  # the Mach number only sets the weakly-compressible reference
    missing = [k for k in need if k not in values]
    if missing:
        raise ParticleFormatError(f"{where}: attribute(s) {', '.join(missing)} missing (give them in the file or as "
                                  f"{', '.join('--' + k.replace('_', '-') for k in missing)}); the case "
                                  f"{case.name} needs them to judge the run")
    options = {o.name: o.default for o in RUN_OPTIONS}
    # h/dx only sizes the case's own layout here (setup); the dataset records the input's or NaN
    options.update(resolution=values.pop("resolution"), t_end=float(run.times[-1]), n_outputs=len(run.times) - 1,
                   hdx=values.pop("hdx", options["hdx"]))
    params = {o.name: values.get(o.name, o.default) for o in case.parameters}
    return RunConfig(case.name, options, params)


def _checked(option, value, where):
    if isinstance(value, np.generic):
        value = value.item()
    try:
        return option.check(value)
    except ConfigError as e:
        raise ParticleFormatError(f"{where}: {e}") from None


def code_labels(run: ParticleRun, cli: dict) -> dict:
    """code_name, code_version and scheme: from the options or the file (they must agree)."""
    out = {}
    for key in CODE_ATTRS:
        file_v, cli_v = run.attrs.get(key), cli.get(key)
        if file_v is not None and cli_v is not None and str(file_v) != str(cli_v):
            raise ParticleFormatError(f"--{key.replace('_', '-')}: {cli_v!r} differs from the input's attribute "
                                      f"{key} = {file_v!r}")
        value = cli_v if cli_v is not None else file_v
        if value is None and key != "scheme":  # the program that wrote the files (a PySPH folder)
            value = run.attrs.get(f"writer_{key}")
        if value is None or not str(value).strip():
            raise ParticleFormatError(f"{run.source or 'input'}: attribute {key} missing (give it in the file or as "
                                      f"--{key.replace('_', '-')}): a scored run names the code it judges")
        out[key] = str(value)
    return out


def check_case_matches(run: ParticleRun, case):
    named = run.attrs.get("case")
    if named is not None and str(named) != case.name:
        raise ParticleFormatError(f"--case: {case.name} but the input says case = {named!r}")
    if case.name not in SCOREABLE and not getattr(case, "source_file", None):
        raise ParticleFormatError(f"--case: {case.name} cannot be scored from particles (its metrics need the "
                                  f"solver's walls or internals); scoreable: {', '.join(SCOREABLE)}")


def check_domain(run: ParticleRun, case, config, setup):
    """The particles must lie in the case's domain: inside a periodic box at every output
    (half a spacing of slack); at t = 0, spread over the case's initial layout's extent
    within 1.5 spacings on each side."""
    where = run.source or "input"
    dx = 1.0 / config.resolution
    x, y = run.fields["x"], run.fields["y"]
    box = setup.box
    lo, hi = np.asarray(box.lo, float), np.asarray(box.hi, float)
    periodic = tuple(bool(p) for p in box.periodic)
    for k, (c, name) in enumerate(((x, "x"), (y, "y"))):
        if periodic[k] and (c.min() < lo[k] - 0.5 * dx or c.max() > hi[k] + 0.5 * dx):
            raise ParticleFormatError(f"{where}: {name} spans [{c.min():.4g}, {c.max():.4g}], outside the case "
                                      f"{case.name}'s periodic box [{lo[k]:g}, {hi[k]:g}] (in the case's units; "
                                      "a file in other units gives length_scale)")
    if run.times[0] == 0.0 and "u" in run.fields and "v" in run.fields:
        # the case's initial flow: a speed off by more than a factor 2 is another flow or other units
        theirs = float(np.max(np.hypot(run.fields["u"][0], run.fields["v"][0])))
        mine = float(np.max(np.hypot(*np.asarray(setup.particles.vel).T)))
        if mine > 0 and not 0.5 <= theirs / mine <= 2.0:
            raise ParticleFormatError(f"{where}: at t = 0 the largest speed is {theirs:.4g}, the case {case.name}'s "
                                      f"initial flow has {mine:.4g} (in the case's units; a file in other units "
                                      "gives time_scale / length_scale, --time-scale / --length-scale)")
    if run.times[0] == 0.0:
        ours = setup.particles.pos
        for k, name in enumerate(("x", "y")):
            c0 = run.fields[name][0]
            for edge, theirs, mine in (("min", c0.min(), ours[:, k].min()), ("max", c0.max(), ours[:, k].max())):
                if abs(theirs - mine) > 1.5 * dx:
                    raise ParticleFormatError(f"{where}: at t = 0 {name} {edge} is {theirs:.4g}, the case "
                                              f"{case.name}'s layout at resolution {config.resolution} has "
                                              f"{mine:.4g} (more than 1.5 dx apart: another domain, another "
                                              "resolution or other units?)")


def truncate_to(run: ParticleRun, t_end) -> ParticleRun:
    """The outputs up to ``t_end``; the input must reach it (ParticleFormatError otherwise)."""
    tol = 1e-9 * max(1.0, abs(t_end))
    if run.times[-1] < t_end - tol:
        raise ParticleFormatError(f"--t-end: {t_end:g} but the input {run.source or ''} ends at t = "
                                  f"{run.times[-1]:g}; the case cannot judge the run at a time it does not reach")
    keep = run.times <= t_end + tol
    return ParticleRun(times=run.times[keep], fields={k: v[keep] for k, v in run.fields.items()}, attrs=run.attrs,
                       source=run.source)


# --------------------------------------------------------------------------------------------
# Metrics


def _frame_inputs(run: ParticleRun, k: int, fills: dict):
    """Arrays of output ``k``: each field from the run, or from ``fills`` where it is missing.
    Mass and volume by their definitions from each other and the density (m = rho V)."""
    f = {name: (run.fields[name][k] if name in run.fields else fills[name]) for name in PROBED}
    if "m" not in run.fields and "rho" in run.fields and "V" in run.fields:
        f["m"] = run.fields["rho"][k] * run.fields["V"][k]
    if "V" not in run.fields and "m" in run.fields and "rho" in run.fields:
        f["V"] = run.fields["m"][k] / run.fields["rho"][k]
    if "rho" not in run.fields and "m" in run.fields and "V" in run.fields:
        f["rho"] = run.fields["m"][k] / run.fields["V"][k]
    return f


def missing_fields(run: ParticleRun) -> list[str]:
    """The probed fields the run lacks (mass, volume, density count as present when the other
    two give them by m = rho V)."""
    have = set(run.fields)
    for a, b, c in (("m", "rho", "V"), ("V", "m", "rho"), ("rho", "m", "V")):
        if a not in have and b in have and c in have:
            have.add(a)
    return [f for f in PROBED if f not in have]


def _evaluate(case, config, setup, run, k, fills):
    f = _frame_inputs(run, k, fills)
    pos = np.column_stack([run.fields["x"][k], run.fields["y"][k]])
    frame = ParticleFrame(pos, np.column_stack([f["u"], f["v"]]), f["rho"], f["V"], f["p"], f["m"],
                          setup.viscosity_mu, run.times[k])
    out = particle_diagnostics(frame, setup.body_force)
    out.update({k2: float(v) for k2, v in case.metrics(frame, float(run.times[k]), config).items()})
    return out


def _fills(n, seed, missing):
    rng = np.random.default_rng(seed)
    return {name: rng.uniform(0.5, 1.5, n) if name in missing else None for name in PROBED}


def probe_dependencies(values_a: dict, values_b: dict) -> set:
    """Names whose value differs between two evaluations with different fills (or is not finite)."""
    out = set()
    for name, a in values_a.items():
        b = values_b.get(name)
        if b is None or np.shape(a) != np.shape(b) or not np.allclose(a, b, rtol=1e-12, atol=0.0, equal_nan=True):
            out.add(name)
    return out


def score_series(run: ParticleRun, case, config, setup):
    """Per output: the diagnostics and case metrics that the run's fields determine, the
    summary, and ``missing`` metric -> the missing field(s) it needs."""
    missing = missing_fields(run)
    n = run.n_particles
    base_fill = _fills(n, 1, missing)
    records_a = [_evaluate(case, config, setup, run, k, base_fill) for k in range(len(run.times))]
    names = list(records_a[0])
    series_a = {name: np.array([r[name] for r in records_a]) for name in names}
    needs = {}
    try:
        summary_a = _summary(case, run.times, series_a, config)
    except _SummaryNeeds as e:
        summary_a, needs["summary"] = {}, [f"series {e}"]
    for j, field in enumerate(missing):
        other = {**base_fill, field: np.random.default_rng(100 + j).uniform(1.5, 2.5, n)}
        records_b = [_evaluate(case, config, setup, run, k, other) for k in range(len(run.times))]
        series_b = {name: np.array([r[name] for r in records_b]) for name in names}
        summary_b = _summary(case, run.times, series_b, config) if summary_a else {}
        for name in probe_dependencies(series_a, series_b) | probe_dependencies(summary_a, summary_b):
            needs.setdefault(name, []).append(field)
    series = {k: v for k, v in series_a.items() if k not in needs}
    summary = {k: v for k, v in summary_a.items() if k not in needs}
    return series, summary, needs


def _summary(case, times, series, config) -> dict:
    """The case's summary of ``series``; a KeyError (a series the run cannot give) is raised
    as what the case's summary needs."""
    try:
        return {k: float(v) for k, v in case.summary(np.asarray(times, float), series, config).items()}
    except KeyError as e:
        raise _SummaryNeeds(str(e)) from None


class _SummaryNeeds(KeyError):
    """The case's summary asked for a series a scored run cannot have (a code term)."""


# --------------------------------------------------------------------------------------------
# The run dataset


def file_sha1(path) -> str:
    h = hashlib.sha1()
    paths = sorted(p for p in Path(path).rglob("*") if p.is_file()) if Path(path).is_dir() else [Path(path)]
    for p in paths:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def score(run: ParticleRun, case, cli: dict | None = None, input_path=None):
    """The run dataset of ``run`` judged by ``case`` (every check before any metric)."""
    import xarray as xr

    from sphverify.external.format import to_case_units
    from sphverify.provenance import code_key, provenance
    from sphverify.runner import label_variables

    t0 = time.perf_counter()
    cli = dict(cli or {})
    run = to_case_units(run)
    check_structure(run)
    check_case_matches(run, case)
    labels = code_labels(run, cli)
    if cli.get("t_end") is not None:
        run = truncate_to(run, float(cli["t_end"]))
    config = resolve_config(run, case, cli)
    setup = case.setup(config)
    check_domain(run, case, config, setup)
    series, summary, needs = score_series(run, case, config, setup)
    ds = xr.Dataset({k: ("time", np.asarray(v, float)) for k, v in series.items()},
                    coords={"time": np.asarray(run.times, float)})
    for k, v in summary.items():
        ds[k] = float(v)
    label_variables(ds, case)
    missing_metrics = {name: (f"needs {', '.join(fs)} ({'; '.join(FIELDS[f][0] for f in fs)}), which the input "
                              "lacks" if name != "summary" else f"the case's summary needs the {fs[0]}, which a "
                              "scored run cannot give") for name, fs in sorted(needs.items())}
    for name, what in CODE_TERMS.items():
        missing_metrics[name] = f"needs {what}, which the particle format does not carry"
    if case.name == "taylor-green" and config.reference == "none":
        for name in ("discretisation_error_l1", "compressibility_error_l1"):
            missing_metrics[name] = ("needs --reference weakly-compressible (the weakly-compressible flow of our "
                                     "linear equation of state at the run's Mach number; not assumed for another code)")
    attrs = run.attrs
    resolved = {"case": case.name, **config.options, "case_params": dict(config.case_params)}
    resolved.update(scheme=labels["scheme"], code=labels["code_name"], code_version=labels["code_version"],
                    **{k: str(attrs[k]) for k in ("kernel", "integrator", "viscosity", "eos") if k in attrs})
    for k in ("kernel", "integrator", "viscosity", "eos", "diffusion", "shifting"):
        if k not in attrs:
            resolved[k] = f"{labels['code_name']}'s"  # the scored code's own choice, not ours
    resolved.pop("threads", None)
    hdx = float(config.hdx) if ("hdx" in attrs or cli.get("hdx") is not None) else math.nan
    resolved["hdx"] = None if math.isnan(hdx) else hdx
    ds.attrs.update(
        case=case.name, scheme=labels["scheme"], viscosity=resolved["viscosity"], diffusion=resolved["diffusion"],
        kernel=resolved["kernel"], integrator=resolved["integrator"],
        hdx=hdx, resolution=int(config.resolution),
        n_particles=int(run.n_particles), h=hdx / config.resolution,
        dx=1.0 / config.resolution, c0=float(setup.c0), config=json.dumps(resolved, sort_keys=True, default=str),
        status="ok", failure="{}", error="",
        wall_time_s=float(attrs.get("process_time_s", math.nan)), run_time_s=float(attrs.get("run_time_s", math.nan)),
        n_steps=int(attrs.get("n_steps", -1)), n_rhs=-1, n_neighbour_rebuilds=-1, dt=float(attrs.get("dt", math.nan)),
        thread_tuning="scored run (the code's own threads)",
        scored=1, scored_code=labels["code_name"], scored_code_version=labels["code_version"],
        scored_input=str(input_path or run.source), scored_input_sha1=file_sha1(input_path) if input_path else "",
        scored_attrs=json.dumps({k: (v.item() if isinstance(v, np.generic) else v) for k, v in attrs.items()},
                                default=str),
        missing_fields=", ".join(missing_fields(run)) or "none",
        missing_metrics=json.dumps(missing_metrics, sort_keys=True),
        score_time_s=time.perf_counter() - t0,
        **{f"scorer_{k}": v for k, v in provenance(1).items()},
        **code_key(getattr(case, "source_file", case.name)),
    )
    ds.attrs.update(provenance(1))
    for k in OPTIONAL_ATTRS:
        if k in attrs and k not in ds.attrs:
            ds.attrs[f"scored_{k}"] = attrs[k] if isinstance(attrs[k], (int, float, str)) else str(attrs[k])
    return ds


# --------------------------------------------------------------------------------------------
# Command line


def _parser(case=None):
    from sphverify.runargs import add_option as _add_option

    p = argparse.ArgumentParser(prog="sphverify score", allow_abbrev=False,
                                description="Judge another code's particles by a case's metrics; write a run dataset.")
    p.add_argument("input", help="particles: a .nc file of the format (docs/particle_format.md), a .csv file or "
                   "folder, a .vtu/.vtk file or folder, or a PySPH output folder")
    p.add_argument("--case", required=True, help=f"the case ({', '.join(SCOREABLE)})")
    p.add_argument("--out", required=True, help="run dataset to write (.nc); never the input")
    p.add_argument("--format", default="auto", choices=("auto", "netcdf", "csv", "vtk", "pysph"),
                   help="input format (default: from the file name and contents)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--particles-out", default=None, metavar="FILE.nc",
                   help="also write the input converted to the particle format")
    for key in CODE_ATTRS:
        p.add_argument("--" + key.replace("_", "-"), dest=key, default=None,
                       help=f"{key.replace('_', ' ')} (when the input does not say)")
    for key in ("length_scale", "time_scale", "density_scale"):
        p.add_argument("--" + key.replace("_", "-"), dest=key, default=None, type=float, metavar="FLOAT",
                       help=f"the case's unit of {key.split('_')[0]} in the input's units (when the input does not "
                       "say; default 1)")
    for o in RUN_OPTIONS:
        if o.name in ("resolution", "hdx", "t_end"):
            from sphverify.config import Option

            help_text = {"resolution": "particles per unit length (when the input does not say)",
                         "hdx": "h/dx (when the input does not say)",
                         "t_end": "judge the outputs up to this time (the input must reach it)"}[o.name]
            _add_option(p, Option(o.name, None, o.type, help_text, low=o.low, high=o.high, low_open=o.low_open))
    if case is not None and case.parameters:
        g = p.add_argument_group(f"parameters of case {case.name} (when the input does not say)")
        for o in case.parameters:
            from sphverify.config import Option

            _add_option(g, Option(o.name, None, o.type, o.help, o.choices, o.low, o.high, o.low_open))
    return p


def _case_name(argv):
    for i, a in enumerate(argv):
        if a == "--case" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--case="):
            return a.split("=", 1)[1]
    return None


def cli_main(argv) -> int:
    from sphverify.cases import load_case
    from sphverify.external.readers import read_input
    from sphverify.external.format import write_particles
    from sphverify.io import check_output, write_dataset

    name = _case_name(argv)
    case = load_case(name) if name and "-h" not in argv and "--help" not in argv else None
    args = _parser(case).parse_args(argv)
    case = case or load_case(args.case)
    inp = Path(args.input)
    if not inp.exists():
        raise ConfigError(f"input: {args.input!r} does not exist")
    inputs = [inp] + (sorted(p for p in inp.rglob("*") if p.is_file()) if inp.is_dir() else [])
    out = check_output(args.out, "--out", (".nc",), overwrite=args.overwrite, inputs=inputs)
    if inp.is_dir() and inp.resolve() in Path(out).resolve().parents:
        raise ConfigError(f"--out: {args.out!r} is inside the input folder {args.input!r}; choose another output")
    particles_out = None
    if args.particles_out:
        particles_out = check_output(args.particles_out, "--particles-out", (".nc",), overwrite=args.overwrite,
                                     inputs=[*inputs, out])
    cli = {k: v for k, v in vars(args).items() if v is not None}
    run = read_input(inp, args.format, case=case)
    for key in ("length_scale", "time_scale", "density_scale"):
        if key in cli:
            if key in run.attrs and float(run.attrs[key]) != cli[key]:
                raise ConfigError(f"--{key.replace('_', '-')}: {cli[key]!r} differs from the input's attribute "
                                  f"{key} = {run.attrs[key]!r}")
            run.attrs[key] = cli[key]
    ds = score(run, case, cli, input_path=inp)
    if particles_out is not None:
        write_particles(run, particles_out, case)
    write_dataset(ds, out)
    absent = json.loads(ds.attrs["missing_metrics"])
    last = {f"final_{k}": float(ds[k].values[-1]) for k in ds.data_vars if ds[k].dims == ("time",)
            and k in getattr(case, "metric_kinds", {})}
    print(json.dumps({"out": str(out), "case": case.name, "code": ds.attrs["scored_code"],
                      "scheme": ds.attrs["scheme"], "n_particles": ds.attrs["n_particles"],
                      "outputs": int(ds.sizes["time"]), **last,
                      "absent": sorted(k for k in absent if k not in CODE_TERMS)}))
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(sys.argv[1:]))
