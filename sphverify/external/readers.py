"""Readers of what SPH codes write, each returning a ``ParticleRun`` (docs/particle_format.md):

* ``netcdf``: the particle format itself (``.nc``);
* ``csv``: one long file with a ``time`` column, or a folder of one file per output time (each
  with a ``time`` column); header names are the format's fields or their aliases (ParaView's
  ``Points:0``, DualSPHysics' ``Pos.x``, ``Vel.x``, ``Rhop``, ``Press``, ``Mass``); ``,`` or ``;``
  separated; ``# key = value`` comment lines before the header are global attributes;
* ``vtk``: ``.vtu``/``.vtk`` particle files (ParaView, DualSPHysics' PartVTK) read by meshio,
  one per output; the times from a ParaView ``.pvd`` collection or each file's ``TimeValue``
  field; particles ordered by an ``Idp``/``id`` point field when there is one; vectors
  ``Vel``/``velocity`` split into u, v;
* ``pysph``: a PySPH output folder (``*_<step>.npz`` or ``.hdf5``), read by PySPH's own loader
  ``pysph.solver.utils.load`` in its venv (``sphverify.external.pysph.convert_folder``).

For folders of files, a ``particle_attrs.json`` next to them holds the global attributes.
"""
from __future__ import annotations

import csv
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from sphverify.external.format import ALIASES, ParticleFormatError, ParticleRun, read_particles_netcdf

ATTRS_FILE = "particle_attrs.json"
# header spellings of other tools, by field (lower case; compared case-insensitively)
EXTRA_ALIASES = {
    "x": ("points:0", "points_0", "pos.x", "posx", "coords_0"),
    "y": ("points:1", "points_1", "pos.y", "posy", "coords_1"),
    "u": ("velocity:0", "velocity_0", "vel.x", "vel:0", "vel_0"),
    "v": ("velocity:1", "velocity_1", "vel.y", "vel:1", "vel_1"),
    "p": ("press",), "rho": ("rhop",), "m": ("mass",), "V": ("volume",),
}
VECTOR_NAMES = {"velocity": ("u", "v"), "vel": ("u", "v"), "points": ("x", "y"), "pos": ("x", "y")}
ID_NAMES = ("idp", "id", "gid", "particle", "particle_id")


def _field_of(header: str):
    h = header.strip().lower()
    for name, aliases in ALIASES.items():
        if h in (a.lower() for a in aliases) or h in EXTRA_ALIASES.get(name, ()):
            return name
    return None


def read_input(path, fmt: str = "auto", case=None) -> ParticleRun:
    """The particles at ``path`` in format ``fmt`` (``auto``: by suffix and folder contents)."""
    path = Path(path)
    fmt = detect_format(path) if fmt == "auto" else fmt
    reader = {"netcdf": read_particles_netcdf, "csv": read_csv, "vtk": read_vtk, "pysph": read_pysph}[fmt]
    run = reader(path)
    if path.is_dir() and (path / ATTRS_FILE).is_file():
        try:
            extra = json.loads((path / ATTRS_FILE).read_text())
        except ValueError as e:
            raise ParticleFormatError(f"{path / ATTRS_FILE}: not valid JSON ({e})") from None
        run.attrs = {**extra, **run.attrs}
    run.attrs.setdefault("input_format", fmt)
    return run


def detect_format(path: Path) -> str:
    if path.is_file():
        suffix = path.suffix.lower()
        for fmt, suffixes in (("netcdf", (".nc",)), ("csv", (".csv", ".txt")), ("vtk", (".vtu", ".vtk", ".pvd"))):
            if suffix in suffixes:
                return fmt
        raise ParticleFormatError(f"input: {str(path)!r}: unknown file type {suffix!r}; give --format")
    if not path.is_dir():
        raise ParticleFormatError(f"input: {str(path)!r} does not exist")
    names = [p.name.lower() for p in path.iterdir()]
    if any(re.search(r"_\d+\.(npz|hdf5|h5)$", n) for n in names):
        return "pysph"
    if any(n.endswith((".vtu", ".vtk", ".pvd")) for n in names):
        return "vtk"
    if any(n.endswith(".csv") for n in names):
        return "csv"
    raise ParticleFormatError(f"input: folder {str(path)!r} holds no particle files (.npz/.hdf5 of PySPH, "
                              ".vtu/.vtk/.pvd, .csv); give --format")


# --------------------------------------------------------------------------------------------
# CSV


def _read_csv_table(path: Path):
    """(attributes, header, rows as float array) of one CSV file."""
    attrs, lines = {}, []
    with open(path, newline="") as fh:
        for line in fh:
            if line.startswith("#"):
                if "=" in line:
                    k, v = line[1:].split("=", 1)
                    attrs[k.strip()] = _attr_value(v.strip())
                continue
            if line.strip():
                lines.append(line)
    if not lines:
        raise ParticleFormatError(f"{path}: no header and no rows")
    sep = ";" if lines[0].count(";") > lines[0].count(",") else ","
    reader = csv.reader(lines, delimiter=sep)
    header = [h.strip() for h in next(reader)]
    try:
        rows = np.array([[float(c) for c in r] for r in reader if r], dtype=float)
    except ValueError as e:
        raise ParticleFormatError(f"{path}: a value is not a number ({e})") from None
    if rows.ndim != 2 or rows.shape[1] != len(header):
        raise ParticleFormatError(f"{path}: rows do not have the {len(header)} columns of the header")
    return attrs, header, rows


def _attr_value(text):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text.strip('"')


def _columns(header, rows, where):
    cols = {}
    for j, h in enumerate(header):
        name = _field_of(h)
        if name is not None and name not in cols:
            cols[name] = rows[:, j]
    lower = [h.strip().lower() for h in header]
    ids = next((rows[:, lower.index(n)] for n in ID_NAMES if n in lower), None)
    times = rows[:, lower.index("time")] if "time" in lower else None
    return cols, ids, times


def read_csv(path: Path) -> ParticleRun:
    path = Path(path)
    files = sorted(path.glob("*.csv")) if path.is_dir() else [path]
    if not files:
        raise ParticleFormatError(f"{path}: no .csv files")
    frames, attrs = [], {}
    for f in files:
        a, header, rows = _read_csv_table(f)
        attrs.update(a)
        cols, ids, times = _columns(header, rows, f)
        if times is None:
            raise ParticleFormatError(f"{f}: no time column (each row needs its output time)")
        for t in np.unique(times):
            sel = times == t
            order = np.argsort(ids[sel], kind="stable") if ids is not None else slice(None)
            frames.append((float(t), {k: v[sel][order] for k, v in cols.items()}))
    return _assemble(frames, attrs, str(path))


def _assemble(frames, attrs, source) -> ParticleRun:
    """Frames (time, {field: (N,)}) sorted by time into a ParticleRun (same particles each)."""
    frames = sorted(frames, key=lambda fr: fr[0])
    times = np.array([t for t, _ in frames])
    if len(np.unique(times)) != len(times):
        raise ParticleFormatError(f"{source}: time {times[np.flatnonzero(np.diff(times) == 0)[0]]:g} appears in "
                                  "more than one file")
    names = set(frames[0][1])
    for t, f in frames:
        if set(f) != names:
            raise ParticleFormatError(f"{source}: the output at t = {t:g} has fields {', '.join(sorted(f))}, the "
                                      f"first has {', '.join(sorted(names))}")
        if len(next(iter(f.values()))) != len(next(iter(frames[0][1].values()))):
            raise ParticleFormatError(f"{source}: the output at t = {t:g} has {len(next(iter(f.values())))} "
                                      f"particles, the first {len(next(iter(frames[0][1].values())))}; the same "
                                      "particles must be in every output")
    fields = {k: np.stack([f[k] for _, f in frames]) for k in names}
    return ParticleRun(times=times, fields=fields, attrs=attrs, source=source)


# --------------------------------------------------------------------------------------------
# VTK / VTU


def _pvd_times(pvd: Path) -> list[tuple[float, Path]]:
    try:
        root = ET.parse(pvd).getroot()
    except ET.ParseError as e:
        raise ParticleFormatError(f"{pvd}: not a ParaView collection ({e})") from None
    out = []
    for ds in root.iter("DataSet"):
        try:
            t = float(ds.get("timestep"))
        except (TypeError, ValueError):
            raise ParticleFormatError(f"{pvd}: DataSet {ds.get('file')!r}: timestep {ds.get('timestep')!r} is not a "
                                      "number") from None
        if not ds.get("file") or not (pvd.parent / ds.get("file")).is_file():
            raise ParticleFormatError(f"{pvd}: DataSet file {ds.get('file')!r} does not exist")
        out.append((t, (pvd.parent / ds.get("file")).resolve()))
    if not out:
        raise ParticleFormatError(f"{pvd}: no DataSet entries")
    return out


def _vtk_frame(path: Path):
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as e:  # meshio raises many types for a file it cannot parse
        raise ParticleFormatError(f"{path}: not a readable VTK file ({type(e).__name__}: {e})") from None
    fields = {"x": mesh.points[:, 0].astype(float), "y": mesh.points[:, 1].astype(float)}
    ids = None
    for name, values in mesh.point_data.items():
        values = np.asarray(values)
        key = name.strip().lower()
        if key in ID_NAMES:
            ids = values.ravel()
        elif values.ndim == 2 and values.shape[1] >= 2 and key in VECTOR_NAMES:
            a, b = VECTOR_NAMES[key]
            fields.setdefault(a, values[:, 0].astype(float))
            fields.setdefault(b, values[:, 1].astype(float))
        else:
            f = _field_of(name)
            if f is not None and values.ndim == 1:
                fields.setdefault(f, values.astype(float))
    t = None
    for name in ("TimeValue", "time", "Time"):
        if name in mesh.field_data:
            t = float(np.asarray(mesh.field_data[name]).ravel()[0])
    if ids is not None:
        order = np.argsort(ids, kind="stable")
        fields = {k: v[order] for k, v in fields.items()}
    return t, fields


def read_vtk(path: Path) -> ParticleRun:
    path = Path(path)
    pvds = [path] if path.suffix.lower() == ".pvd" else sorted(path.glob("*.pvd")) if path.is_dir() else []
    if pvds:
        listed = _pvd_times(pvds[0])
        frames = [(t, _vtk_frame(f)[1]) for t, f in listed]
    else:
        files = sorted(path.glob("*.vt[uk]")) if path.is_dir() else [path]
        if not files:
            raise ParticleFormatError(f"{path}: no .vtu/.vtk files")
        frames = []
        for f in files:
            t, fields = _vtk_frame(f)
            if t is None:
                raise ParticleFormatError(f"{f}: no time (no TimeValue field and no .pvd collection next to it); "
                                          "give the times in a ParaView .pvd file")
            frames.append((t, fields))
    return _assemble(frames, {}, str(path))


# --------------------------------------------------------------------------------------------
# PySPH


def read_pysph(path: Path) -> ParticleRun:
    from sphverify.external.pysph_env import convert_folder

    return convert_folder(Path(path))


# --------------------------------------------------------------------------------------------
# Writers of the same layouts (tests, examples, and codes that want to write them)


def write_csv(run: ParticleRun, path, per_time: bool = False) -> list[Path]:
    """``run`` as one long CSV file (``per_time`` False) or a folder of one file per output,
    with ``# key = value`` attribute lines, a ``time`` and an ``id`` column."""
    path = Path(path)
    names = [k for k in ("x", "y", "u", "v", "p", "rho", "m", "V") if k in run.fields]
    head = "".join(f"# {k} = {v}\n" for k, v in run.attrs.items()) + ",".join(["time", "id", *names]) + "\n"
    n = run.n_particles

    def rows(k):
        block = np.column_stack([np.full(n, run.times[k]), np.arange(n), *(run.fields[f][k] for f in names)])
        return "".join(",".join(repr(float(c)) if j != 1 else str(int(c)) for j, c in enumerate(r)) + "\n"
                       for r in block)

    if not per_time:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(head + "".join(rows(k) for k in range(len(run.times))))
        return [path]
    path.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(len(run.times)):
        f = path / f"particles_{k:04d}.csv"
        f.write_text(head + rows(k))
        out.append(f)
    return out


def write_vtk(run: ParticleRun, folder, stem: str = "particles") -> Path:
    """``run`` as one ``.vtu`` per output (vertices; ``velocity`` vector, ``pressure``,
    ``density``, ``mass``, ``volume``, ``id``) and a ParaView ``.pvd`` collection of their times;
    attributes in ``particle_attrs.json``. Returns the .pvd path."""
    import meshio

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = run.n_particles
    entries = []
    for k, t in enumerate(run.times):
        data = {"id": np.arange(n, dtype=np.int64)}
        if "u" in run.fields and "v" in run.fields:
            data["velocity"] = np.column_stack([run.fields["u"][k], run.fields["v"][k], np.zeros(n)])
        for f, name in (("p", "pressure"), ("rho", "density"), ("m", "mass"), ("V", "volume")):
            if f in run.fields:
                data[name] = np.asarray(run.fields[f][k], float)
        points = np.column_stack([run.fields["x"][k], run.fields["y"][k], np.zeros(n)])
        name = f"{stem}_{k:04d}.vtu"
        meshio.Mesh(points, [("vertex", np.arange(n).reshape(-1, 1))], point_data=data).write(folder / name)
        entries.append(f'    <DataSet timestep="{float(t)!r}" part="0" file="{name}"/>')
    pvd = folder / f"{stem}.pvd"
    pvd.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                   + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n")
    (folder / ATTRS_FILE).write_text(json.dumps({k: (v.item() if isinstance(v, np.generic) else v)
                                                 for k, v in run.attrs.items()}, default=str))
    return pvd
