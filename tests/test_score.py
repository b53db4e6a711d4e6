"""``sphverify score``: the exact solution written in each format scores exact, our own
solver's particles written in each format score what the in-process metrics gave, and bad
inputs stop with one line before any work."""
import json

import numpy as np
import pytest

from sphverify.cases import load_case
from sphverify.cases.base import lattice
from sphverify.cli import main
from sphverify.external.format import ParticleRun, write_particles
from sphverify.external.readers import read_input, write_csv, write_vtk
from sphverify.io import read_dataset

RE = 100.0
TG_ATTRS = dict(case="taylor-green", code_name="exact", code_version="1", scheme="exact", resolution=16, hdx=1.5,
                re=RE, mach=0.1, reference="none")
FORMATS = ("netcdf", "csv-long", "csv-folder", "vtk")


def exact_taylor_green(n=16, times=(0.0, 0.05, 0.1, 0.15, 0.2)):
    case = load_case("taylor-green")
    pos = lattice(n, n, 1.0 / n)
    f = {k: [] for k in ("x", "y", "u", "v", "p", "rho", "m")}
    for t in times:
        ue, pe = case.exact_velocity(pos, t, RE), case.exact_pressure(pos, t, RE)
        for k, v in zip(f, (pos[:, 0], pos[:, 1], ue[:, 0], ue[:, 1], pe, np.ones(n * n), np.full(n * n, n**-2.0))):
            f[k].append(v)
    return ParticleRun(np.array(times), {k: np.array(v) for k, v in f.items()}, dict(TG_ATTRS, resolution=n))


def exact_elliptical_drop(resolution=16, times=(0.0, 0.2, 0.4, 0.6)):
    case = load_case("elliptical-drop")
    from sphverify.cases.oscillating_drop import drop_particles

    pos0, vol, _ = drop_particles(resolution, 1.0, "lattice")
    f = {k: [] for k in ("x", "y", "u", "v", "p", "rho", "m")}
    for t in times:
        pos = case.exact_positions(pos0, t)
        ue, pe = case.exact_fields(pos, t)
        for k, v in zip(f, (pos[:, 0], pos[:, 1], ue[:, 0], ue[:, 1], pe, np.ones(len(pos)), vol)):
            f[k].append(v)
    attrs = dict(case="elliptical-drop", code_name="exact", code_version="1", scheme="exact", resolution=resolution)
    return ParticleRun(np.array(times), {k: np.array(v) for k, v in f.items()}, attrs)


def write_as(run, fmt, folder, case):
    """``run`` written in ``fmt`` under ``folder``; returns the path ``score`` reads."""
    if fmt == "netcdf":
        return write_particles(run, folder / "run.nc", case)
    if fmt == "csv-long":
        return write_csv(run, folder / "run.csv")[0]
    if fmt == "csv-folder":
        write_csv(run, folder / "csv", per_time=True)
        return folder / "csv"
    write_vtk(run, folder / "vtk")
    return folder / "vtk"


def score_cli(path, case, out, *extra):
    code = main(["score", str(path), "--case", case, "--out", str(out), *extra])
    assert code == 0
    return read_dataset(out)


@pytest.mark.parametrize("fmt", FORMATS)
def test_exact_taylor_green_scores_exact_in_every_format(fmt, tmp_path):
    case = load_case("taylor-green")
    path = write_as(exact_taylor_green(), fmt, tmp_path, case)
    ds = score_cli(path, "taylor-green", tmp_path / "scored.nc")
    # round-off of sums over 256 particles of O(1) terms: 1e-13 is a hundred times above it
    for name in ("velocity_error_l1", "pressure_error_l1"):
        assert np.max(np.abs(ds[name].values)) < 1e-13, (name, ds[name].values)
    # the lattice's max speed is exactly proportional to U e^{bt}: the fitted rate is exact
    assert abs(float(ds["decay_rate_ratio"]) - 1.0) < 1e-10
    assert ds.attrs["scored_code"] == "exact" and ds.attrs["status"] == "ok"
    assert json.loads(ds.attrs["config"])["scheme"] == "exact"


@pytest.mark.parametrize("fmt", FORMATS)
def test_exact_elliptical_drop_scores_exact_in_every_format(fmt, tmp_path):
    case = load_case("elliptical-drop")
    path = write_as(exact_elliptical_drop(), fmt, tmp_path, case)
    ds = score_cli(path, "elliptical-drop", tmp_path / "scored.nc")
    # the flow map moves a lattice symmetric under x <-> y: the moment ratio gives a to round-off
    for name in ("semi_axis_error", "velocity_error_l1", "pressure_error_l1"):
        assert np.max(np.abs(ds[name].values)) < 1e-12, (name, ds[name].values)
    assert np.max(np.abs(ds["kinetic_energy_ratio"].values - 1.0)) < 1e-12
    assert np.max(np.abs(ds["strain_rate_fit"].values - ds["strain_rate_exact"].values)) < 1e-12


def our_run_with_particles(case_name, **options):
    """One run of our solver with, at every output, the in-process metrics and diagnostics and
    the particle fields (original order) as a ParticleRun."""
    from sphverify.config import RunConfig
    from sphverify.runner import build_simulation

    case = load_case(case_name)
    config = RunConfig.build(case, threads=1, **options)
    sim = build_simulation(case, config)
    frames = []

    def observer(s):
        out = case.metrics(s, s.time, config)
        f = s.current_fields()
        frames.append({"x": f["pos"][:, 0], "y": f["pos"][:, 1], "u": f["vel"][:, 0], "v": f["vel"][:, 1],
                       "p": f["pressure"], "rho": f["rho"], "m": f["mass"], "V": f["volume"]})
        return out

    times, records = sim.run(config.t_end, n_outputs=config.n_outputs, observer=observer)
    run = ParticleRun(np.array(times), {k: np.stack([fr[k] for fr in frames]) for k in frames[0]},
                      {"case": case_name, "code_name": "sphverify", "code_version": "test", "scheme": config.scheme,
                       "resolution": config.resolution, "hdx": config.hdx,
                       **{k: v for k, v in config.case_params.items()}})
    return case, run, records


@pytest.mark.parametrize("fmt", FORMATS)
def test_our_particles_score_the_in_process_metrics(fmt, tmp_path):
    case, run, records = our_run_with_particles("taylor-green", resolution=12, t_end=0.04, n_outputs=2,
                                                reference="none")
    ds = score_cli(write_as(run, fmt, tmp_path, case), "taylor-green", tmp_path / "scored.nc")
    # the same formula on the same particles; only the summation order differs (solver order
    # against file order): 1e-12 relative is far above that round-off
    for name in ("velocity_error_l1", "pressure_error_l1", "kinetic_energy", "max_speed", "angular_momentum",
                 "linear_momentum_x", "min_density", "max_density"):
        ours = np.array([r[name] for r in records])
        np.testing.assert_allclose(ds[name].values, ours, rtol=1e-12, atol=1e-15, err_msg=name)
    missing = json.loads(ds.attrs["missing_metrics"])
    assert "internal_energy" in missing and "energy_balance_residual" in missing
    assert "internal_energy" not in ds and "energy_balance_residual" not in ds


def test_our_elliptical_drop_particles_score_the_in_process_metrics(tmp_path):
    case, run, records = our_run_with_particles("elliptical-drop", resolution=10, t_end=0.05, n_outputs=2)
    ds = score_cli(write_as(run, "netcdf", tmp_path, case), "elliptical-drop", tmp_path / "scored.nc")
    for name in ("semi_axis_a", "semi_axis_error", "velocity_error_l1", "pressure_error_l1", "kinetic_energy_ratio"):
        ours = np.array([r[name] for r in records])
        np.testing.assert_allclose(ds[name].values, ours, rtol=1e-11, atol=1e-14, err_msg=name)


def test_a_missing_field_leaves_out_exactly_the_metrics_that_need_it(tmp_path):
    run = exact_taylor_green()
    del run.fields["p"], run.fields["m"], run.fields["rho"]
    ds = score_cli(write_as(run, "netcdf", tmp_path, load_case("taylor-green")), "taylor-green",
                   tmp_path / "scored.nc")
    missing = json.loads(ds.attrs["missing_metrics"])
    assert "pressure_error_l1" not in ds and "needs p" in missing["pressure_error_l1"]
    assert "kinetic_energy" not in ds and "needs m" in missing["kinetic_energy"]
    assert "min_density" not in ds and "rho" in missing["min_density"]
    # what needs only positions and velocities is still there, and still exact
    assert np.max(ds["velocity_error_l1"].values) < 1e-13 and "decay_rate_ratio" in ds
    assert ds.attrs["missing_fields"] == "rho, V, p, m"


def _fails(capsys, argv, *words):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)
    return err


def test_bad_inputs_stop_with_one_line_before_any_work(tmp_path, capsys):
    case = load_case("taylor-green")
    out = tmp_path / "out.nc"
    run = exact_taylor_green()
    good = write_as(run, "netcdf", tmp_path, case)
    # the output is the input
    _fails(capsys, ["score", str(good), "--case", "taylor-green", "--out", str(good), "--overwrite"], "input")
    # the output inside an input folder
    folder = write_as(run, "csv-folder", tmp_path, case)
    _fails(capsys, ["score", str(folder), "--case", "taylor-green", "--out", str(folder / "x.nc")], "input folder")
    # a missing position field
    nox = ParticleRun(run.times, {k: v for k, v in run.fields.items() if k != "x"}, run.attrs)
    _fails(capsys, ["score", str(write_particles(nox, tmp_path / "nox.nc")), "--case", "taylor-green", "--out",
                    str(out)], "missing field", "x")
    # a missing case parameter
    nore = ParticleRun(run.times, run.fields, {k: v for k, v in run.attrs.items() if k != "re"})
    _fails(capsys, ["score", str(write_particles(nore, tmp_path / "nore.nc")), "--case", "taylor-green", "--out",
                    str(out)], "re", "--re")
    # the command line contradicts the file
    _fails(capsys, ["score", str(good), "--case", "taylor-green", "--re", "1000", "--out", str(out)], "--re", "100")
    # another domain: the box [0, 2]^2
    wide = ParticleRun(run.times, {**run.fields, "x": 2 * run.fields["x"]}, run.attrs)
    _fails(capsys, ["score", str(write_particles(wide, tmp_path / "wide.nc")), "--case", "taylor-green", "--out",
                    str(out)], "periodic box")
    # another flow or other units: speeds 10 times the case's at t = 0
    fast = ParticleRun(run.times, {**run.fields, "u": 10 * run.fields["u"], "v": 10 * run.fields["v"]}, run.attrs)
    _fails(capsys, ["score", str(write_particles(fast, tmp_path / "fast.nc")), "--case", "taylor-green", "--out",
                    str(out)], "largest speed", "--time-scale")
    # another case
    _fails(capsys, ["score", str(good), "--case", "elliptical-drop", "--out", str(out)], "taylor-green")
    # time ranges the case cannot judge
    only0 = ParticleRun(run.times[:1], {k: v[:1] for k, v in run.fields.items()}, run.attrs)
    _fails(capsys, ["score", str(write_particles(only0, tmp_path / "only0.nc")), "--case", "taylor-green", "--out",
                    str(out)], "only t = 0")
    back = ParticleRun(run.times[::-1].copy(), run.fields, run.attrs)
    _fails(capsys, ["score", str(write_particles(back, tmp_path / "back.nc")), "--case", "taylor-green", "--out",
                    str(out)], "not increasing")
    _fails(capsys, ["score", str(good), "--case", "taylor-green", "--t-end", "0.5", "--out", str(out)],
           "--t-end", "ends at t = 0.2")
    assert not out.exists()


def test_t_end_judges_the_outputs_up_to_it(tmp_path):
    good = write_as(exact_taylor_green(), "netcdf", tmp_path, load_case("taylor-green"))
    ds = score_cli(good, "taylor-green", tmp_path / "s.nc", "--t-end", "0.1")
    assert ds["time"].values.tolist() == [0.0, 0.05, 0.1]
    assert json.loads(ds.attrs["config"])["t_end"] == 0.1


def test_scales_convert_a_file_in_other_units(tmp_path):
    """A run in metres and seconds (L = 2 m, L/U = 0.5 s) with its scales reads as the case's."""
    run = exact_elliptical_drop()
    ls, ts = 2.0, 0.5
    dims = {"x": 1, "y": 1, "u": 1, "v": 1, "p": 2, "m": 2}
    fields = {k: v * ls ** dims.get(k, 0) / ts ** {"u": 1, "v": 1, "p": 2}.get(k, 0) for k, v in run.fields.items()}
    scaled = ParticleRun(run.times * ts, fields, {**run.attrs, "length_scale": ls, "time_scale": ts})
    back = read_input(write_particles(scaled, tmp_path / "si.nc"))
    ds = score_cli(tmp_path / "si.nc", "elliptical-drop", tmp_path / "s.nc")
    assert back.attrs["length_scale"] == ls
    assert np.max(ds["semi_axis_error"].values) < 1e-12 and np.max(ds["velocity_error_l1"].values) < 1e-12


def test_a_runner_study_takes_the_runner_s_options_and_refuses_ours(tmp_path):
    from sphverify.config import ConfigError
    from sphverify.sweep import parse_study, plan_runs

    base = {"case": "taylor-green", "runner": "pysph", "fixed": {"t_end": 0.1, "re": 100.0},
            "sweep": {"scheme": ["edac", "tvf"], "resolution": [16, 24]}}
    study = parse_study(base, output=tmp_path / "s")
    runs = plan_runs(study)
    assert sorted(r.config.resolved()["scheme"] for r in runs) == ["edac", "edac", "tvf", "tvf"]
    assert all(r.config.resolved()["code"] == "PySPH" and r.config.t_end == 0.1 for r in runs)
    # PySPH's example fixes its speed of sound: Mach 0.1 whatever the study's default
    assert runs[0].config.resolved()["case_params"]["mach"] == 0.1
    with pytest.raises(ConfigError, match="scheme"):
        parse_study({**base, "sweep": {"scheme": ["5"], "resolution": [16]}}, output=tmp_path / "t")
    with pytest.raises(ConfigError, match="runner"):
        parse_study({**base, "runner": "dualsphysics"}, output=tmp_path / "u")
    with pytest.raises(ConfigError, match="viscosity"):
        plan_runs(parse_study({**base, "fixed": {"viscosity": "mg"}}, output=tmp_path / "v"))
    with pytest.raises(ConfigError, match="no PySPH example"):
        parse_study({**base, "case": "hydrostatic"}, output=tmp_path / "w")


def test_cross_code_page_puts_a_scored_code_beside_ours(tmp_path):
    """Our particles scored as another code ("othercode") sit beside our own runs: the page
    renders, and its rows of the two codes carry the same errors and the same observed order
    (the same particles through the same formula)."""
    from sphverify.external.score import score
    from sphverify.io import write_dataset
    from sphverify.report.crosscode import case_groups, comparison_rows, crosscode_section
    from sphverify.report.data import load_study_data

    ours_dir, theirs_dir = tmp_path / "studies" / "ours", tmp_path / "studies" / "theirs"
    for res in (10, 12):
        case, run, _ = our_run_with_particles("elliptical-drop", resolution=res, t_end=0.05, n_outputs=2)
        ds_ours = score(run, case)  # our run's own numbers, code name "sphverify" ...
        config = json.loads(ds_ours.attrs["config"])
        config.pop("code")
        ds_ours.attrs["config"] = json.dumps(config)  # ... as a run of ours records them (no code key)
        write_dataset(ds_ours, ours_dir / "runs" / f"r{res}.nc")
        run.attrs.update(code_name="othercode", code_version="9")
        ds = score(run, case)
        ds.attrs["run_time_s"] = 1.0 * res  # a cost to plot against
        write_dataset(ds, theirs_dir / "runs" / f"r{res}.nc")
    studies = [load_study_data(ours_dir), load_study_data(theirs_dir)]
    assert set(case_groups(studies)) == {"elliptical-drop"}
    rows = {r["code"]: r for r in comparison_rows(studies, "semi_axis_error")}
    assert set(rows) == {"sphverify", "othercode"}
    assert rows["sphverify"]["points"][0][:2] == rows["othercode"]["points"][0][:2]
    assert rows["sphverify"]["order"] == pytest.approx(rows["othercode"]["order"], rel=1e-12)

    class Writer:  # records what the page writes
        def __init__(self):
            self.items = []

        def heading(self, text, level=1):
            self.items.append(("heading", text))

        def note(self, text):
            self.items.append(("note", text))

        def figure(self, fig, caption=""):
            self.items.append(("figure", caption))

        def table(self, t):
            self.items.append(("table", t.title))

    w = Writer()
    crosscode_section(w, studies)
    kinds = [k for k, _ in w.items]
    assert kinds.count("figure") >= 3 and ("heading", "elliptical-drop: othercode, sphverify") in w.items
    from sphverify.report.crosscode import markdown

    text = markdown(studies)
    assert "### elliptical-drop, semi_axis_error" in text and "othercode: scheme=5 [theirs]" in text


def test_a_study_of_files_scores_each_and_reuses_it(tmp_path):
    """``runner = "files"``: each point names a particle file; the sweep scores them into run
    files (the same numbers as ``score``), a second sweep reuses them, a missing file is
    refused when the study is planned."""
    from sphverify.config import ConfigError
    from sphverify.external.score import score
    from sphverify.sweep import parse_study, plan_runs, run_study

    expected = {}
    for res in (10, 12):
        case, run, _ = our_run_with_particles("elliptical-drop", resolution=res, t_end=0.05, n_outputs=2)
        run.attrs.update(code_name="othercode", code_version="3", scheme="x")
        write_particles(run, tmp_path / f"p{res}.nc", case)
        expected[res] = score(run, case)["semi_axis_error"].values[-1]
    data = {"case": "elliptical-drop", "runner": "files", "fixed": {"code_name": "othercode", "scheme": "x"},
            "combination": [{"input": f"p{res}.nc", "resolution": res} for res in (10, 12)]}
    study = parse_study(data, base_dir=tmp_path, output=tmp_path / "study")
    result = run_study(study, progress=False)
    assert result.failed == [] and len(result.ran) == 2
    c = result.combined
    got = sorted(float(v) for v in c["final_semi_axis_error"].values.ravel() if np.isfinite(v))
    assert got == sorted(float(v) for v in expected.values())
    assert all(json.loads(s)["code"] == "othercode" for s in c["config"].values.ravel() if s)
    again = run_study(parse_study(data, base_dir=tmp_path, output=tmp_path / "study"), progress=False)
    assert again.ran == [] and len(again.skipped) == 2
    with pytest.raises(ConfigError, match="does not exist"):
        plan_runs(parse_study({**data, "combination": [{"input": "nope.nc", "resolution": 10}]}, base_dir=tmp_path,
                              output=tmp_path / "s2"))
    with pytest.raises(ConfigError, match="code_name"):
        plan_runs(parse_study({**data, "fixed": {"scheme": "x"}}, base_dir=tmp_path, output=tmp_path / "s3"))


def test_a_run_dataset_with_snapshots_is_scored_as_it_ran(tmp_path):
    """``sphverify run --snapshots 3`` then ``sphverify score`` of that file: the metrics at the
    snapshot times are the run's own (same particles, same formula); the mass is not in the
    snapshots, so the kinetic energy is absent and says so."""
    from sphverify.config import RunConfig
    from sphverify.runner import run_case

    case = load_case("taylor-green")
    config = RunConfig.build(case, resolution=12, t_end=0.04, n_outputs=2, threads=1, snapshots=3, reference="none")
    ran = run_case(case, config)
    from sphverify.io import write_dataset

    write_dataset(ran, tmp_path / "run.nc")
    ds = score_cli(tmp_path / "run.nc", "taylor-green", tmp_path / "scored.nc")
    assert ds["time"].values.tolist() == ran["time"].values.tolist()  # snapshots at every output here
    np.testing.assert_allclose(ds["velocity_error_l1"].values, ran["velocity_error_l1"].values, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ds["pressure_error_l1"].values, ran["pressure_error_l1"].values, rtol=1e-12,
                               atol=1e-15)
    assert "kinetic_energy" not in ds and "needs m" in json.loads(ds.attrs["missing_metrics"])["kinetic_energy"]
    assert ds.attrs["scored_code"] == "sphverify" and ds.attrs["scheme"] == "5"


def test_dualsphysics_style_vtk_files_are_read(tmp_path, capsys):
    """Legacy .vtk files in DualSPHysics' PartVTK naming (Idp, Vel, Rhop, Press, Mass; particles
    in another order per file) with a ParaView .pvd for the times: the exact solution scores
    exact; without the .pvd (DualSPHysics' VTK files carry no time) the input is refused."""
    import meshio

    run = exact_taylor_green()
    n = run.n_particles
    rng = np.random.default_rng(3)
    entries = []
    for k, t in enumerate(run.times):
        order = rng.permutation(n)  # the code's own particle order, changing between files
        f = {name: run.fields[name][k][order] for name in run.fields}
        mesh = meshio.Mesh(np.column_stack([f["x"], f["y"], np.zeros(n)]), [("vertex", np.arange(n).reshape(-1, 1))],
                           point_data={"Idp": order.astype(np.int32), "Vel": np.column_stack([f["u"], f["v"], np.zeros(n)]),
                                       "Rhop": f["rho"], "Press": f["p"], "Mass": f["m"]})
        mesh.write(tmp_path / f"PartFluid_{k:04d}.vtk")
        entries.append(f'<DataSet timestep="{float(t)!r}" file="PartFluid_{k:04d}.vtk"/>')
    (tmp_path / "particle_attrs.json").write_text(json.dumps(run.attrs))
    _fails(capsys, ["score", str(tmp_path), "--case", "taylor-green", "--out", str(tmp_path.parent / "x.nc")],
           "no time", ".pvd")
    (tmp_path / "run.pvd").write_text('<VTKFile type="Collection"><Collection>' + "".join(entries)
                                      + "</Collection></VTKFile>")
    ds = score_cli(tmp_path, "taylor-green", tmp_path.parent / "scored.nc")
    assert np.max(ds["velocity_error_l1"].values) < 1e-13 and np.max(ds["pressure_error_l1"].values) < 1e-13
    assert "kinetic_energy" in ds and ds.sizes["time"] == len(run.times)
