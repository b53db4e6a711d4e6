"""Study files: reading and validating a study TOML (cases, options, axes, combinations,
refinement paths) and planning its runs (names, configurations, threads)."""
from __future__ import annotations

import itertools
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

from sphverify.cases import load_case
from sphverify.cases.base import checked_setup
from sphverify.config import RUN_OPTION_BY_NAME, ConfigError, RunConfig
from sphverify.convergence import RefinementPath
from sphverify.cost import default_outputs_within_steps, estimate_cost
from sphverify.external.runners import plan_config, runner_case
from sphverify.results import COMBINED_FILE, CONVERGENCE_FILE, LOCK_FILE, RUNS_DIR, STATUS_MISSING, STATUS_NOT_IN_STUDY  # noqa: F401
from sphverify.results import STUDIES_DIR as DEFAULT_OUTPUT_ROOT

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser as a package
    import tomli as tomllib


CLI_NAME = "sweep"


STUDY_KEYS = ("case", "name", "description", "output", "fixed", "sweep", "combination", "convergence",
              "runner",  # runner: another code makes the runs (sphverify.external.runners)
              "perturbation")


# the perturbation axis (``[perturbation]``, one key): ``dt_scale`` multiplies every run's time
# step (through its CFL number; 1.0, the unperturbed run, must be among the values), or any
# run option (e.g. ``seed`` of a lattice perturbation; the first value is the nominal run)
DT_SCALE = "dt_scale"
DT_SCALE_RANGE = (0.5, 2.0)


CONVERGENCE_KEYS = ("metric", "against", "fit_range", "asymptotic_range", "order_tolerance", "floor_fraction",
                    "expected_order", "expected_order_source", "min_order", "path", "claim")


PATH_KEYS = ("name", "where", "hdx_law", "resolutions", "claim")  # claim: an id of sphverify.claims


HDX_LAW_KEYS = ("coefficient", "exponent", "reference")












# run configurations are compared without these when deciding whether a finished run is reusable
CONFIG_KEYS_NOT_AFFECTING_RESULTS = ("threads",)






# letters and digits of any script (\w: "études" is a name), no ".", "..", hidden or option-like names
_SAFE_NAME = re.compile(r"^\w[\w.+-]*$")


@dataclass
class Study:
    """A validated study: what to run and where the results go."""

    name: str
    case_spec: str  # what load_case gets: a built-in name or an absolute .py path
    case: object
    fixed: dict
    axes: tuple[str, ...]  # swept options, sorted by name
    points: list[dict]  # one dict axis -> value per run, in run order
    output: Path
    description: str = ""
    convergence: dict | None = None
    # {"axis", "values", "nominal"}: the axis whose runs are one result perturbed (spread)
    perturbation: dict | None = None
    source: str = "study"  # the file name, for messages
    text: str = ""  # the TOML text, kept as provenance


@dataclass(frozen=True)
class PlannedRun:
    """One run of a study: its file name, its point on the axes and its validated config."""

    name: str
    point: dict
    options: dict
    config: RunConfig
    case_spec: str = ""


def load_study(path, output=None) -> Study:
    """Read and validate a study file (see the module docstring); ``output`` overrides its
    output folder. Raises ConfigError naming the offending key."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"study: file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path.name}: not valid TOML ({e})") from None
    study = parse_study(data, source=path.name, base_dir=path.parent, default_name=path.stem, output=output)
    study.text = text
    return study


def parse_study(data: dict, *, source="study", base_dir=".", default_name="study", output=None) -> Study:
    """Validate a parsed study table; every option value is type- and range-checked here, the
    combinations of options when the runs are planned (``plan_runs``)."""
    unknown = sorted(set(data) - set(STUDY_KEYS))
    if unknown:
        raise ConfigError(f"{source}: unknown key(s) {', '.join(unknown)}; known: {', '.join(STUDY_KEYS)}")
    case_spec = _require_string(data, "case", source)
    if case_spec.endswith(".py") and not Path(case_spec).is_absolute():
        case_spec = str((Path(base_dir) / case_spec).resolve())
    try:
        case = load_case(case_spec)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None
    runner = _optional_string(data, "runner", source)
    if runner is not None:  # another code's runs: the runner's options (sphverify.external.runners)
        case = runner_case(runner, case, source, base_dir)
    name = _optional_string(data, "name", source) or default_name
    if not _SAFE_NAME.match(name):
        raise ConfigError(f"{source}: name: {name!r} must be letters (of any script), digits and _.+- only, starting "
                          "with a letter, digit or _ (it names a folder)")
    description = _optional_string(data, "description", source) or ""
    out = output if output is not None else (_optional_string(data, "output", source) or DEFAULT_OUTPUT_ROOT / name)

    fixed = _option_table(data.get("fixed", {}), "fixed", case, source)
    paths = _path_tables(data.get("convergence"), case, source)
    axes, points = _study_points(data, case, source, _path_points(paths))
    both = sorted(set(fixed) & set(axes))
    if both:
        raise ConfigError(f"{source}: {', '.join(both)} both fixed and swept; keep it in one of [fixed] / [sweep]")
    perturbation = _perturbation_table(data.get("perturbation"), case, source, axes, fixed)
    convergence = _convergence_table(data.get("convergence"), axes, source, paths, fixed)
    if perturbation is not None:
        axis = perturbation["axis"]
        axes = tuple(sorted(axes + (axis,)))
        points = [{**p, axis: v} for p in points for v in perturbation["values"]]
    return Study(name=name, case_spec=case_spec, case=case, fixed=fixed, axes=axes, points=points,
                 output=Path(out), description=description, convergence=convergence, source=source,
                 perturbation=perturbation)


def _perturbation_table(table, case, source, axes, fixed) -> dict | None:
    """``[perturbation]``: one key, a list of values; every point of the study is run once per
    value, and the combined dataset reports the spread of each result over them."""
    if table is None:
        return None
    where = f"{source}: [perturbation]"
    if not isinstance(table, dict) or len(table) != 1:
        raise ConfigError(f"{where}: expected one key with a list of values, e.g. dt_scale = [0.99, 1.0, 1.01] "
                          "or seed = [1, 2, 3]")
    (axis, values), = table.items()
    if axis in axes or axis in fixed:
        raise ConfigError(f"{where}: {axis} is swept or fixed already; a perturbation axis is a separate one")
    if not isinstance(values, list) or len(values) < 2:
        raise ConfigError(f"{where}: {axis}: expected a list of at least 2 values, got {values!r}")
    if axis == DT_SCALE:
        lo, hi = DT_SCALE_RANGE
        for v in values:
            if not _is_number(v) or not lo <= v <= hi:
                raise ConfigError(f"{where}: dt_scale: expected numbers in [{lo:g}, {hi:g}], got {v!r}")
        typed = [float(v) for v in values]
        if 1.0 not in typed:
            raise ConfigError(f"{where}: dt_scale: must include 1.0 (the unperturbed run), got {values!r}")
        nominal = 1.0
    else:
        typed = [check_option_value(case, axis, v, f"{where} {axis}[{i}]") for i, v in enumerate(values)]
        nominal = typed[0]
    if len(set(typed)) != len(typed):
        raise ConfigError(f"{where}: {axis}: repeated value in {values!r}")
    return {"axis": axis, "values": typed, "nominal": nominal}


def _require_string(data, key, source):
    value = data.get(key)
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{source}: {key}: required, a non-empty string (got {value!r})")
    return value


def _optional_string(data, key, source):
    value = data.get(key)
    if value is not None and not isinstance(value, str):
        raise ConfigError(f"{source}: {key}: expected a string, got {value!r}")
    return value


def option_names(case) -> dict:
    """Every option a run of ``case`` accepts (run options and case parameters) by name."""
    return {**RUN_OPTION_BY_NAME, **{o.name: o for o in case.parameters}}


def check_option_value(case, key, value, where):
    """``value`` converted to the option's type; ConfigError naming ``where`` and the key
    for an unknown option, a non-scalar or a bad value."""
    options = option_names(case)
    if key not in options:
        raise ConfigError(f"{where}: unknown option {key!r}; known: {', '.join(sorted(options))}")
    if isinstance(value, (dict, list)) or value is None:
        raise ConfigError(f"{where}: {key}: expected a single value, got {value!r}")
    try:
        return options[key].check(value)
    except ConfigError as e:
        raise ConfigError(f"{where}: {key}: {e}") from None


def _option_table(table, label, case, source) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {label}: expected a table, got {table!r}")
    return {k: check_option_value(case, k, v, f"{source}: [{label}]") for k, v in table.items()}


def _study_points(data, case, source, path_points=()) -> tuple[tuple[str, ...], list[dict]]:
    """The swept axes and every run's point: the product of ``[sweep]``, then the listed
    combinations, then the points of refinement paths with ``resolutions`` (duplicates
    dropped, first occurrence kept)."""
    sweep = data.get("sweep", {})
    combos = data.get("combination", [])
    if not isinstance(sweep, dict):
        raise ConfigError(f"{source}: sweep: expected a table of lists, got {sweep!r}")
    if not isinstance(combos, list) or not all(isinstance(c, dict) for c in combos):
        raise ConfigError(f"{source}: combination: expected [[combination]] tables")
    combos = list(combos) + list(path_points)
    if not sweep and not combos:
        raise ConfigError(f"{source}: needs a [sweep] table, [[combination]] tables or a [[convergence.path]] "
                          "with resolutions (nothing to sweep)")
    axis_values = {}
    for key, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: [sweep] {key}: expected a non-empty list of values, got {values!r}")
        typed = [check_option_value(case, key, v, f"{source}: [sweep] {key}[{i}]") for i, v in enumerate(values)]
        if len(set(typed)) != len(typed):
            raise ConfigError(f"{source}: [sweep] {key}: repeated value in {values!r}")
        axis_values[key] = typed
    axes = tuple(sorted(axis_values)) if axis_values else tuple(sorted(combos[0]))
    points = [dict(zip(axes, vs)) for vs in itertools.product(*(axis_values[a] for a in axes))] if axis_values else []
    for i, combo in enumerate(combos):
        where = f"{source}: [[combination]] #{i + 1}"
        if set(combo) != set(axes):
            raise ConfigError(f"{where}: sets {', '.join(sorted(combo)) or 'nothing'}; every point must set "
                              f"exactly the swept axes {', '.join(axes)}")
        points.append({a: check_option_value(case, a, combo[a], where) for a in axes})
    unique, seen = [], set()
    for p in points:  # a set of keys: linear in the number of points
        key = json.dumps(p, sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return axes, unique


def _path_tables(table, case, source) -> list[dict]:
    """The validated ``[[convergence.path]]`` tables (refinement paths, convergence module)."""
    if not isinstance(table, dict) or "path" not in table:
        return []
    entries = table["path"]
    where0 = f"{source}: [[convergence.path]]"
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries) or not entries:
        raise ConfigError(f"{where0}: expected one or more [[convergence.path]] tables")
    out, names = [], set()
    for i, e in enumerate(entries):
        where = f"{where0} #{i + 1}"
        unknown = sorted(set(e) - set(PATH_KEYS))
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(PATH_KEYS)}")
        name = _require_string(e, "name", where)
        if name in names:
            raise ConfigError(f"{where}: name: {name!r} is used by another path")
        names.add(name)
        w = e.get("where", {})
        if not isinstance(w, dict):
            raise ConfigError(f"{where}: where: expected a table, e.g. where = {{ hdx = 2.0 }}")
        path = {"name": name, "where": {k: check_option_value(case, k, v, f"{where}: where") for k, v in w.items()}}
        if "claim" in e:
            path["claim"] = _claim_id(e["claim"], where)
        if "hdx_law" in e:
            law = e["hdx_law"]
            if not isinstance(law, dict) or set(law) - set(HDX_LAW_KEYS) or not {"coefficient", "exponent"} <= set(law):
                raise ConfigError(f"{where}: hdx_law: expected {{ coefficient = C, exponent = EPS, reference = R }} "
                                  "(hdx = C (resolution / R)^EPS; reference defaults to 1)")
            for k, lo, hi in (("coefficient", 0.0, 20.0), ("exponent", -1.0, 1.0), ("reference", 0.0, 1e6)):
                v = law.get(k, 1.0)
                if not _is_number(v) or not lo < v < hi:
                    raise ConfigError(f"{where}: hdx_law.{k}: expected a number in ({lo:g}, {hi:g}), got {v!r}")
            if "hdx" in path["where"]:
                raise ConfigError(f"{where}: hdx is set by hdx_law; remove it from where")
            path["hdx_law"] = {k: float(law.get(k, 1.0)) for k in HDX_LAW_KEYS}
        if "resolutions" in e:
            res = e["resolutions"]
            if not isinstance(res, list) or not res:
                raise ConfigError(f"{where}: resolutions: expected a non-empty list of resolutions")
            path["resolutions"] = [check_option_value(case, "resolution", r, f"{where}: resolutions") for r in res]
            if "hdx_law" not in path and "hdx" not in path["where"]:
                raise ConfigError(f"{where}: resolutions: needs hdx_law or where.hdx to place the points")
            if "hdx_law" in path:  # each point's h/dx, named with the law that gave it
                law = path["hdx_law"]
                for r in path["resolutions"]:
                    hdx = law["coefficient"] * (r / law["reference"]) ** law["exponent"]
                    try:
                        check_option_value(case, "hdx", hdx, f"{where}")
                    except ConfigError as err:
                        default = "" if "reference" in e["hdx_law"] else \
                            " (reference not given, so it is 1: did you mean reference = the first resolution?)"
                        raise ConfigError(
                            f"{where}: hdx_law gives hdx = {hdx:.4g} at resolution {r} (hdx = {law['coefficient']:g} "
                            f"(resolution / {law['reference']:g})^{law['exponent']:g}){default}; "
                            f"{str(err).rsplit(': ', 1)[-1]}") from None
        out.append(path)
    return out


def _path_points(paths) -> list[dict]:
    """The points that paths with ``resolutions`` add to the study."""
    points = []
    for d in paths:
        path = RefinementPath.from_dict(d)
        for r in d.get("resolutions", ()):
            hdx = path.hdx(r) if path.hdx_exponent is not None else d["where"]["hdx"]
            points.append({**d["where"], "resolution": r, "hdx": hdx})
    return points


def _convergence_table(table, axes, source, paths=(), fixed=None) -> dict | None:
    if table is None:
        return None
    where = f"{source}: [convergence]"
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table")
    unknown = sorted(set(table) - set(CONVERGENCE_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(CONVERGENCE_KEYS)}")
    out = {"metric": _require_string(table, "metric", where), "against": table.get("against", "resolution")}
    if out["against"] not in axes:
        raise ConfigError(f"{where}: against: {out['against']!r} is not a swept axis ({', '.join(axes)})")
    if "fit_range" in table and "asymptotic_range" in table:
        raise ConfigError(f"{where}: give asymptotic_range or its older name fit_range, not both")
    for key in ("asymptotic_range", "fit_range"):
        if key in table:
            fr = table[key]
            if (not isinstance(fr, list) or len(fr) != 2 or not all(_is_number(v) for v in fr) or not fr[0] < fr[1]):
                raise ConfigError(f"{where}: {key}: expected [lo, hi] with lo < hi, got {fr!r}")
            out["asymptotic_range"] = [float(fr[0]), float(fr[1])]
    if "claim" in table:
        out["claim"] = _claim_id(table["claim"], where)
    if "expected_order_source" in table:
        if not isinstance(table["expected_order_source"], str):
            raise ConfigError(f"{where}: expected_order_source: expected a string (the theory and its reference)")
        out["expected_order_source"] = table["expected_order_source"]
    for d in paths:
        for k in d["where"]:
            if k not in axes and k not in (fixed or {}):
                raise ConfigError(f"{where}: path {d['name']!r}: where.{k}: not a swept axis or fixed option")
        if "hdx_law" in d and not {"hdx", "resolution"} <= set(axes):
            raise ConfigError(f"{where}: path {d['name']!r}: hdx_law needs hdx and resolution as swept axes")
    if paths:
        out["paths"] = [{k: v for k, v in d.items()} for d in paths]
    for key, lo, hi in (("order_tolerance", 0.0, math.inf), ("floor_fraction", 0.0, 1.0),
                        ("expected_order", 0.0, math.inf), ("min_order", -math.inf, math.inf)):
        if key in table:
            v = table[key]
            if not _is_number(v) or not lo < v < hi:
                raise ConfigError(f"{where}: {key}: expected a number in ({lo:g}, {hi:g}), got {v!r}")
            out[key] = float(v)
    return out


def _claim_id(value, where) -> str:
    """A claim id of the registry (``sphverify.claims``), else a ConfigError naming the known ones."""
    from sphverify.claims import CLAIMS

    if not isinstance(value, str) or value not in CLAIMS:
        raise ConfigError(f"{where}: claim: {value!r} is not a claim of sphverify.claims; known: "
                          + ", ".join(sorted(CLAIMS)))
    return value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def format_value(value) -> str:
    """Stable text of an option value in a file name: ints as is, floats as their shortest
    round-trip repr (1.5, 2.0, 1e-05), strings with unusual characters replaced by '_'."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    return re.sub(r"[^A-Za-z0-9.+-]", "_", str(value))


def run_file_name(case_name: str, point: dict) -> str:
    """``<case>__<axis>-<value>__...`` over the swept axes sorted by name (no extension)."""
    parts = [format_value(case_name)] + [f"{k}-{format_value(point[k])}" for k in sorted(point)]
    return "__".join(parts)


def available_cores() -> int:
    """Cores this process may use (affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def threads_per_run(study: Study, jobs: int, distributed: bool):
    """Numba threads each run gets, from the thread policy ``solver.threads.threads_for``:
    None when the study sets ``threads`` itself, and with one local job (each run then
    takes the solver's default: 1 thread below ``SERIAL_BELOW_PARTICLES`` particles, else
    the cores other processes leave free, decided when the run starts); 1 on a Dask cluster
    (its workers' cores are unknown here) and when ``cores // jobs`` is 1; else a function
    of the run's RunConfig giving ``min(threads_for(n_particles), cores // jobs)``."""
    if "threads" in study.fixed or "threads" in study.axes:
        return None
    if distributed:
        return 1
    if jobs <= 1:
        return None
    from solver.threads import threads_for

    cores = available_cores()
    if cores // jobs <= 1:
        return 1

    def per_run(config):
        return threads_for(checked_setup(study.case, config).particles.n, jobs=jobs, cores=cores)

    return per_run


def plan_runs(study: Study, threads=None) -> list[PlannedRun]:
    """Every run of the study with its validated RunConfig (all built before any run, so a
    bad combination such as hdx below the kernel's minimum fails up front)."""
    runs, names = [], {}
    for point in study.points:
        name = run_file_name(study.case.name, point)
        options = {**study.fixed, **point}
        if threads is not None and not callable(threads):
            options["threads"] = threads
        label = ", ".join(f"{k}={v}" for k, v in point.items())
        if name in names:  # two values formatting alike, e.g. strings differing only in '/'
            raise ConfigError(f"{study.source}: points {names[name]} and {label} give the same run name {name}")
        names[name] = label
        try:
            if getattr(study.case, "runner", None):  # another code's run (sphverify.external.runners)
                runs.append(PlannedRun(name=name, point=point, options=options, config=plan_config(study.case, options),
                                       case_spec=study.case_spec))
                continue
            dt_scale = options.pop(DT_SCALE, None)
            config = RunConfig.build(study.case, **options)
            if "n_outputs" not in options:  # the default output count, capped as `sphverify run` caps it
                config = default_outputs_within_steps(study.case, config)
                if config.n_outputs != RunConfig.build(study.case, **options).n_outputs:
                    options["n_outputs"] = config.n_outputs
            if dt_scale is not None and dt_scale != 1.0:  # the nominal run stays the unperturbed one
                config = _scaled_step(study, config, options, dt_scale)
            if callable(threads):  # threads_per_run: a function of the run's config
                options["threads"] = threads(config)
                config = RunConfig.build(study.case, **options)
        except ConfigError as e:
            raise ConfigError(f"{study.source}: run {label}: {e}") from None
        runs.append(PlannedRun(name=name, point=point, options=options, config=config, case_spec=study.case_spec))
    return runs


def _scaled_step(study: Study, config: RunConfig, options: dict, dt_scale: float) -> RunConfig:
    """``config`` with its time step times ``dt_scale``: the CFL number scaled (the delta+
    shift, a displacement per step, scales with it, so the physics per unit time is the same);
    refused where another limit (viscous, body force) sets the step and the CFL would not move it."""
    options["cfl"] = config.resolved()["cfl"] * dt_scale
    scaled = RunConfig.build(study.case, **options)
    dt0, dt1 = estimate_cost(study.case, config).dt, estimate_cost(study.case, scaled).dt
    if not math.isclose(dt1, dt0 * dt_scale, rel_tol=1e-9):
        raise ConfigError(f"[perturbation] dt_scale: {dt_scale:g} changes the step from {dt0:.4g} to {dt1:.4g}, "
                          f"not by {dt_scale:g}: the viscous or body-force limit sets it, not the CFL")
    return scaled


def check_parallelism(study: Study, jobs: int | None, scheduler: str | None) -> int:
    """The validated number of local jobs (``jobs x threads <= cores``)."""
    if scheduler is not None:
        if jobs is not None:
            raise ConfigError("--jobs: not used with --scheduler (the cluster's workers set the parallelism)")
        return 1
    jobs = 1 if jobs is None else jobs
    cores = available_cores()
    if not 1 <= jobs <= cores:
        raise ConfigError(f"--jobs: {jobs} is out of range; must be in [1, {cores}] (the cores available)")
    fixed_threads = study.fixed.get("threads")
    swept_threads = max((p["threads"] for p in study.points if "threads" in p), default=None)
    threads = fixed_threads or swept_threads
    if threads is not None and jobs * threads > cores:
        raise ConfigError(f"--jobs: {jobs} jobs x {threads} threads per run exceeds the {cores} cores")
    return jobs


def run_path(study: Study, run: PlannedRun) -> Path:
    """The file of one planned run (the executors write it, the combination reads it)."""
    return study.output / RUNS_DIR / f"{run.name}.nc"
