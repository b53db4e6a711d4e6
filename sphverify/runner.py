"""Run one case with one configuration and return an xarray Dataset with provenance."""
from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import xarray as xr

from solver import (
    LinearEOS,
    Simulation,
    SimulationUnstable,
    TaitEOS,
    kernel_from_name,
    registry,
)
from solver.walls import MirrorWalls
from sphverify.cases.base import Case, checked_values
from sphverify.config import RunConfig
from sphverify.cases.base import CaseResultError, checked_setup
from sphverify.cost import take_probe_setup
from sphverify.io import atomic_path
from sphverify.ownership import record
from sphverify.provenance import code_key, provenance

# time-series variables every run records (docs/schemes.md "Energy"), with units/meaning
DIAGNOSTIC_ATTRS = {
    "kinetic_energy": "E_k = sum m |u|^2 / 2",
    "internal_energy": "E_c = sum m e(rho)",
    "potential_energy": "E_p of the body force",
    "viscous_dissipated_energy": "time integral of P_v = -sum m u . viscous",
    "diffusion_dissipated_energy": "time integral of P_d = -sum m p/rho^2 D",
    "energy_balance_residual": "E_k + E_p + E_c + E_v + E_d minus its initial value",
    "viscous_power": "P_v",
    "diffusion_power": "P_d",
    "linear_momentum_x": "sum m u",
    "linear_momentum_y": "sum m v",
    "angular_momentum": "sum m (x v - y u)",
    "max_speed": "max |u|",
}


class CaseCodeFailed(Exception):
    """A case's ``metrics`` or ``summary`` raised: the run keeps what it recorded and says
    which function, file and line failed."""

    def __init__(self, where: str, error: Exception):
        super().__init__(f"{where}: {type(error).__name__}: {error}")
        self.where, self.error = where, error

    def diagnosis(self, t: float) -> dict:
        import traceback

        if isinstance(self.error, CaseResultError):  # a value of the wrong kind: where the method is
            return {"reason": f"case {self.where} raised", "error": str(self.error), "file": self.error.file,
                    "line": self.error.line, "time": float(t)}
        frames = traceback.extract_tb(self.error.__traceback__)
        frame = frames[-1] if frames else None
        return {"reason": f"case {self.where} raised", "error": f"{type(self.error).__name__}: {self.error}",
                "file": frame.filename if frame else "?", "line": frame.lineno if frame else 0, "time": float(t)}


def non_finite_metrics(ds) -> list[str]:
    """Names of the dataset's case metrics and summaries (series or scalars) with a NaN/inf
    (the solver's own diagnostics are checked by the blow-up detection instead)."""
    bad = []
    for name, var in ds.data_vars.items():
        if name in DIAGNOSTIC_ATTRS or name in ("energy_balance_residual",) or "snapshot" in var.dims:
            continue
        if var.dtype.kind == "f" and var.size and not np.all(np.isfinite(var.values)):
            bad.append(name)
    return bad


def _scheme_is_corrected(name) -> bool:
    return registry.schemes[name].component.corrected


def _component(kind, name, config, **extra):
    """The solver component ``--<kind> name`` (None for "none") from its registry entry: the
    run options it declares plus ``extra``."""
    return None if name == "none" else registry.entry(kind, name).from_options(config, **extra)


SNAPSHOT_ATTRS = {"x": ("particle x", "length"), "y": ("particle y", "length"), "u": ("velocity u", "speed"),
                  "v": ("velocity v", "speed"), "pressure": ("pressure", "pressure"), "rho": ("density", "density"),
                  "free_surface": ("free-surface flag, div r < 1.5 (Lee et al. 2008)", "1")}


def label_variables(ds: xr.Dataset, case) -> xr.Dataset:
    """CF-style ``long_name`` and ``units`` on every variable and coordinate of a run dataset,
    from the case's declarations (``Case.units``, ``Case.metric_attrs``)."""
    for name in ds.variables:
        if name in ("time", "snapshot_time"):
            ds[name].attrs.update(long_name="time" if name == "time" else "time of the snapshot",
                                  units=case.units.get("time", "unknown"))
        elif name in SNAPSHOT_ATTRS and "particle" in ds[name].dims:
            long_name, kind = SNAPSHOT_ATTRS[name]
            ds[name].attrs.update(long_name=long_name, units=case.units.get(kind, kind))
        elif name not in ds.dims:
            ds[name].attrs.update(case.variable_attrs(name))
    return ds


def build_simulation(case: Case, config: RunConfig) -> Simulation:
    """The solver objects a configuration asks for (all checks happen in constructors)."""
    # the cost probe's setup when it was this very configuration (a case's setup runs once)
    setup = take_probe_setup(case, config) or checked_setup(case, config)
    eos_cls = LinearEOS if config.eos == "linear" else TaitEOS
    eos = eos_cls(c0=setup.c0, rho0=setup.rho0, background_pressure=config.background_pressure)
    # a material viscosity takes the case's mu; the others only their declared options
    mu = {"mu": setup.viscosity_mu} if registry.is_physical_viscosity(config.viscosity) else {}
    viscosity = _component("viscosity", config.viscosity, config, **mu)
    diffusion = _component("diffusion", config.diffusion, config)
    walls = MirrorWalls(tuple(setup.walls), kind=config.walls) if setup.walls else None
    # corrected-scheme ingredients (docs/corrected_scheme.md): "auto" is each one's default
    # "auto": the shifting's own default (on for ipst, off for delta-plus)
    auto = config.shifting != "none" and \
        {f.name: f.default for f in dataclasses.fields(registry.shiftings[config.shifting].cls)}["correct"]
    correct = {"on": True, "off": False, "auto": auto}[config.shift_correction]
    shifting = _component("shifting", config.shifting, config, correct=correct)
    corrected = _scheme_is_corrected(config.scheme)
    kernel_correction = {"on": True, "off": False, "auto": corrected}[config.kernel_correction]
    projection = {"on": True, "off": False,
                  "auto": corrected and not setup.walls}[config.momentum_projection]
    sim = Simulation(
        particles=setup.particles, box=setup.box, h=setup.h, scheme=config.scheme, walls=walls, shifting=shifting,
        kernel=kernel_from_name(config.kernel), eos=eos, viscosity=viscosity, diffusion=diffusion,
        body_force=setup.body_force, integrator=config.integrator, cfl=config.cfl,
        mass_init=config.mass_init, skin=config.skin, threads=config.threads,
        kernel_correction=kernel_correction, momentum_projection=projection,
    )
    sim.setup = setup
    return sim


def run_case(case: Case, config: RunConfig, progress=None, checkpoint=None) -> xr.Dataset:
    """Run ``config`` and return the dataset: the diagnostics and case metrics against
    ``time``, the case's scalar summary, and provenance attributes. An unstable run returns
    the series up to the failure with ``status = "unstable"`` and the diagnosis. With
    ``checkpoint`` (a path) the run saves its state at every output and resumes from it."""
    t_start = time.perf_counter()
    sim = build_simulation(case, config)
    n_rec = config.n_outputs + 1
    snap_at = set(np.unique(np.round(np.linspace(0, n_rec - 1, config.snapshots)).astype(int)).tolist()) \
        if config.snapshots > 0 else set()
    snapshots = []
    record_index = [0]
    # the clocks: the case's metrics (and the reference solution they may evaluate, which the
    # case times itself: ``Case.reference_seconds``) are kept off the solver's time
    observer_s = [0.0]
    reference_clock = getattr(case, "reference_seconds", None)
    reference_s0 = reference_clock() if reference_clock is not None else 0.0

    names = []

    def observer(s):
        t0 = time.perf_counter()
        try:
            # checked here, at the output that produced it: the series so far are kept
            out = checked_values(case, "metrics", case.metrics(s, s.time, config), names or None)
            names[:] = names or list(out)
        except Exception as e:  # the user's code: keep the series so far, say where it failed
            raise CaseCodeFailed("metrics", e) from e
        finally:
            observer_s[0] += time.perf_counter() - t0
        if record_index[0] in snap_at:
            snapshots.append(_snapshot(s))
        record_index[0] += 1
        return out

    status, failure = "ok", {}
    records, times = [], []
    loop_start = time.perf_counter()
    try:
        times, records = sim.run(config.t_end, n_outputs=config.n_outputs, observer=observer, progress=progress,
                                 checkpoint=checkpoint)
    except SimulationUnstable as e:
        status, failure = "unstable", e.diagnosis
        times, records = sim.partial_times, sim.partial_records
    except CaseCodeFailed as e:
        status, failure = "error", e.diagnosis(sim.time)
        times, records = sim.partial_times, sim.partial_records
    loop_s = time.perf_counter() - loop_start
    wall = time.perf_counter() - t_start
    reference_s = (reference_clock() - reference_s0) if reference_clock is not None else 0.0
    solver_s = max(0.0, loop_s - observer_s[0])
    ds, summary_failure = _dataset(case, config, sim, np.asarray(times), records)
    if summary_failure and status == "ok":
        status, failure = "error", summary_failure
    bad = non_finite_metrics(ds)
    if bad and status == "ok":
        status, failure = "nan-metric", {"reason": "non-finite metric", "metrics": bad}
    if bad:
        ds.attrs["non_finite_metrics"] = ", ".join(bad)
    if snapshots:
        ds = label_variables(ds.merge(_snapshot_dataset(snapshots)), case)
    ds.attrs.update(
        status=status,
        failure=json.dumps(failure),
        wall_time_s=float(wall),
        # run_time_s = solver_time_s: the time loop without the case's metrics and reference
        # (what the benchmarks, the peer comparison and the work-precision fronts compare)
        solver_time_s=float(solver_s),
        run_time_s=float(solver_s),
        reference_time_s=float(reference_s),
        metrics_time_s=float(max(0.0, observer_s[0] - reference_s)),
        n_steps=int(sim.step_count),
        n_rhs=int(sim.n_rhs),
        n_neighbour_rebuilds=int(sim.n_rebuilds),
        dt=float(sim.dt),
        **provenance(sim.threads),
        thread_tuning=(sim.thread_tuner.summary() if sim.thread_tuner is not None
                       else f"fixed at {sim.threads} thread{'s' if sim.threads > 1 else ''}"),
        **code_key(getattr(case, "source_file", case.name)),
    )
    return ds


def _dataset(case, config, sim, times, records):
    names = list(records[0].keys()) if records else list(DIAGNOSTIC_ATTRS)
    data = {k: ("time", np.array([r[k] for r in records], dtype=float)) for k in names}
    if records:
        total = sum(data[k][1] for k in ("kinetic_energy", "potential_energy", "internal_energy",
                                          "viscous_dissipated_energy", "diffusion_dissipated_energy"))
        data["energy_balance_residual"] = ("time", total - total[0])
    ds = xr.Dataset(data, coords={"time": times})
    summary_failure = {}
    if records:
        series = {k: ds[k].values for k in ds.data_vars}
        try:
            summary = checked_values(case, "summary", case.summary(times, series, config))
        except Exception as e:  # the series are kept; the run says where the summary failed
            summary, summary_failure = {}, CaseCodeFailed("summary", e).diagnosis(float(times[-1]))
        for k, v in summary.items():
            ds[k] = float(v)
    label_variables(ds, case)
    setup = sim.setup
    ds.attrs.update(
        case=case.name,
        scheme=config.scheme,
        viscosity=config.viscosity,
        diffusion=config.diffusion,
        kernel=config.kernel,
        integrator=config.integrator,
        hdx=float(config.hdx),
        resolution=int(config.resolution),
        n_particles=int(sim.n),
        h=float(setup.h),
        dx=float(setup.dx),
        c0=float(setup.c0),
        config=json.dumps(config.resolved(), sort_keys=True),
    )
    return ds, summary_failure


SNAPSHOT_FIELDS = ("x", "y", "u", "v", "pressure", "rho", "free_surface")


def _snapshot(sim):
    """Particle fields of the current state in the original particle order."""
    f = sim.current_fields()
    inv = np.empty_like(sim.ids)
    inv[sim.ids] = np.arange(sim.n)
    flags = sim.free_surface_flags()[inv]
    return {"time": sim.time, "x": f["pos"][:, 0], "y": f["pos"][:, 1], "u": f["vel"][:, 0], "v": f["vel"][:, 1],
            "pressure": f["pressure"], "rho": f["rho"], "free_surface": flags.astype(np.int8)}


def _snapshot_dataset(snapshots):
    data = {k: (("snapshot", "particle"), np.stack([s[k] for s in snapshots])) for k in SNAPSHOT_FIELDS}
    ds = xr.Dataset(data, coords={"snapshot_time": ("snapshot", [s["time"] for s in snapshots])})
    ds["free_surface"].attrs["long_name"] = "free-surface flag, div r < 1.5 (Lee et al. 2008)"
    return ds


def vtk_path(stem, k: int):
    """The VTK file of snapshot ``k`` of a run written to ``stem.nc``."""
    from pathlib import Path

    stem = Path(stem)
    return stem.parent / f"{stem.name}_{k:03d}.vtu"


def export_vtk(ds: xr.Dataset, stem) -> list:
    """Write each snapshot of ``ds`` as a VTK unstructured grid of vertices (``stem_NNN.vtu``,
    readable in ParaView) with meshio; returns the paths."""
    from pathlib import Path

    import meshio

    stem = Path(stem)
    paths = []
    for k in range(ds.sizes.get("snapshot", 0)):
        s = ds.isel(snapshot=k)
        n = s.sizes["particle"]
        points = np.column_stack([s.x.values, s.y.values, np.zeros(n)])
        mesh = meshio.Mesh(points, [("vertex", np.arange(n).reshape(-1, 1))], point_data={
            "velocity": np.column_stack([s.u.values, s.v.values, np.zeros(n)]),
            "pressure": s.pressure.values, "density": s.rho.values,
            "free_surface": s.free_surface.values.astype(np.int32)})
        path = vtk_path(stem, k)
        with atomic_path(path) as tmp:  # atomically, with the record that marks it as sphverify's
            mesh.write(tmp, file_format="vtu")
        record(path)
        paths.append(path)
    return paths
