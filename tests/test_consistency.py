"""Tests of the operator consistency study (docs/schemes.md "Operators the consistency study
applies", docs/cases.md "Operator consistency").

The fast tests use the reduced study (``run_consistency_study(quick=True)``: Wendland C2 only, one
compiled specialisation) computed once per module, plus a few direct evaluations on small sets.
Each tolerance says where it comes from: the theory's order with the measured pre-asymptotic
deviation, or a measured baseline. Where the measurement contradicts the lecture (or the issue's
wording) the test asserts what is measured and the comment explains why.
"""

import numpy as np
import pytest

from sphverify import consistency as cs

K_NAME = "wendland-c2"


@pytest.fixture(scope="module")
def quick():
    return cs.run_consistency_study(quick=True)


@pytest.fixture(scope="module")
def kernel():
    return cs.KERNELS[K_NAME]()


def _box(ds, **kw):
    sel = dict(particle_set="box", layout="lattice", kernel=K_NAME, region="interior", norm="l2")
    sel.update(kw)
    return sel


def _surface(ds, particle_set="slab", hdx=2.0, **kw):
    sel = dict(particle_set=particle_set, layout="lattice", kernel=K_NAME, region="surface", norm="linf", hdx=hdx)
    sel.update(kw)
    return sel


def _finest(da):
    v = da.values
    return float(v[np.flatnonzero(np.isfinite(v))[-1]])


# ------------------------------------------------------------------ direct evaluations


def _linear(gx, gy):
    return cs.ScalarField("linear", "", lambda x, y: 1.0 + gx * x + gy * y,
                          lambda x, y: np.tile([gx, gy], (len(x), 1)), lambda x, y: 0.0 * x)


@pytest.mark.parametrize("set_name, grad", [("disc", (2.0, -3.0)), ("slab", (0.0, -3.0))])
def test_renormalised_gradient_exact_for_linear_field_on_perturbed_lattice(kernel, set_name, grad):
    # L_i = [sum_j grad_i W_ij (x) (r_j - r_i) V_j]^-1 makes the gradient of a linear field exact
    # on any particle set, surface particles included (the slab is periodic in x, so its linear
    # field varies in y only). Perturbation 0.25 dx: far from a lattice.
    pset = cs.make_set(set_name, "perturbed", 40, 2.0, kernel, 0.25, seed=3)
    f = _linear(*grad)
    res = cs.evaluate_operators(pset, kernel, [f], [])
    exact = f.grad(pset.pos[:, 0], pset.pos[:, 1])
    assert np.abs(res["grad_renorm"][:, 0] - exact).max() < 1e-11
    # the plain gradient is not exact (the surface truncation, and B_i != Id inside)
    assert np.abs(res["grad_plain"][:, 0] - exact).max() > 0.1
    # docs/schemes.md insists on the order of the outer product. For a radial kernel
    # grad_i W_ij = F r_ij is parallel to r_ji, so B_i = -sum_j F r_ji (x) r_ji V_j is symmetric
    # (to round-off: (F dx) dy vs (F dy) dx) and the transposed order is exact as well.
    b = res["B"]
    np.testing.assert_allclose(b[:, 0, 1], b[:, 1, 0], rtol=1e-12, atol=1e-14)
    transposed = np.linalg.solve(np.transpose(b, (0, 2, 1)), res["grad_plain"][:, 0, :, None])[..., 0]
    assert np.abs(transposed - exact).max() < 1e-11


def test_eta_regularisation_bias(kernel):
    # The viscous/Laplacian sums carry r^2/(r^2 + eta^2), eta^2 = 0.01 h^2: in the continuum they
    # tend to (1 - delta) times their targets, delta = eta_bias (1.63 % for Wendland C2). On a
    # lattice at h/dx = 4 the ratio of the eta and eta = 0 Laplacians must match 1 - delta; the
    # residual is the lattice quadrature of the eta factor (measured 2e-4), so 1e-3.
    delta = cs.eta_bias(kernel)
    assert 0.015 < delta < 0.018
    pset = cs.box_set(80, 4.0, kernel)
    sf = cs.SCALAR_FIELDS[0]
    with_eta = cs.evaluate_operators(pset, kernel, [sf], [])
    no_eta = cs.evaluate_operators(pset, kernel, [sf], [], eta2_factor=0.0, neighbours=with_eta["neighbours"])
    lap = sf.lap(pset.pos[:, 0], pset.pos[:, 1])
    big = np.abs(lap) > 0.5 * np.abs(lap).max()
    ratio = np.mean(with_eta["lap"][big, 0] / no_eta["lap"][big, 0])
    assert abs(ratio - (1.0 - delta)) < 1e-3


def _quadratic(name, fx, lap_x, graddiv_x):
    z = lambda x: 0.0 * x
    return cs.VectorField(name, "", lambda x, y: np.stack([fx(x, y), z(x)], -1), None,
                          lambda x, y: np.stack([lap_x + z(x), z(x)], -1),
                          lambda x, y: np.stack([graddiv_x + z(x), z(x)], -1))


def test_mg_and_morris_interior_limits_on_quadratic_fields(kernel):
    # docs/schemes.md checks: MG on u = (y^2, 0) gives mu lap u = (2, 0); on u = (x^2, 0) it gives
    # mu lap u + 2 mu grad div u = (6, 0); Morris gives lap u = (2, 0) for both. Quadratics have
    # no O(h^2) error (the Taylor series ends), so inside a lattice the error is the lattice's
    # fourth-moment floor (measured 0.3 % for MG at h/dx = 4; 1 % tolerance) and, with eta, the
    # bias 1 - delta (test above).
    pset = cs.disc_set(80, 4.0, kernel)
    fields = [_quadratic("y2", lambda x, y: y * y, 2.0, 0.0), _quadratic("x2", lambda x, y: x * x, 2.0, 2.0)]
    inside = pset.region == 0
    delta = cs.eta_bias(kernel)
    for eta2, factor in ((0.0, 1.0), (cs.ETA2_FACTOR, 1.0 - delta)):
        res = cs.evaluate_operators(pset, kernel, [], fields, eta2_factor=eta2)
        mg = res["mg"][inside].mean(0)
        morris = res["morris"][inside].mean(0)
        assert mg[0, 0] == pytest.approx(2.0 * factor, rel=0.01)
        assert mg[1, 0] == pytest.approx(6.0 * factor, rel=0.01)
        assert morris[0, 0] == pytest.approx(2.0 * factor, rel=0.01)
        assert morris[1, 0] == pytest.approx(2.0 * factor, rel=0.01)
        assert np.abs(res["mg"][inside][:, :, 1]).max() < 1e-9


def test_mg_vanishes_for_rigid_rotation_pointwise(kernel):
    # u_ij . r_ij = 0 exactly for u = (-y, x): MG is zero at every particle, surface included,
    # while Morris is not (it is O(1/h) in the surface layer since du/dn != 0).
    pset = cs.disc_set(40, 2.0, kernel)
    rot = [f for f in cs.VECTOR_FIELDS if f.name == "u-rotation"]
    res = cs.evaluate_operators(pset, kernel, [], rot)
    assert np.abs(res["mg"]).max() == 0.0
    assert np.abs(res["morris"][pset.region == 1]).max() > 10.0


def test_lattice_dissipation_limit(kernel):
    # Infinite-lattice power density of u = (x, -y): tends to (1 - delta) x the continuum value
    # as h/dx grows (MG: 2 D:D = 4; Morris: |grad u|^2 = 2, i.e. half of 2 D:D). Measured at
    # h/dx = 4: 0.9861 and 0.4920 (anisotropy of the lattice's fourth moments +0.2 %).
    delta = cs.eta_bias(kernel)
    assert cs.lattice_dissipation_limit(kernel, 4.0, "mg") == pytest.approx(1 - delta, abs=0.005)
    assert cs.lattice_dissipation_limit(kernel, 4.0, "morris") == pytest.approx(0.5 * (1 - delta), abs=0.003)


# ------------------------------------------------------------------ claim 1: interior convergence


@pytest.mark.parametrize("op, field", [("grad-sym", "p-even"), ("grad-ham", "p-even"), ("grad-plain", "p-even"),
                                       ("grad-renorm", "p-even"), ("div", "u-even"),
                                       ("laplacian-eta0", "p-even"), ("morris-eta0", "u-even"),
                                       ("mg-eta0", "u-even")])
def test_interior_second_order_at_large_hdx(quick, op, field):
    # Claim 1: O(h^2) at fixed large h/dx (= 4). Local order between the two finest resolutions;
    # theory 2, measured 1.98-1.99 except MG (eta = 0), 1.76: there the lattice's fourth-moment
    # floor (0.3 % of MG at h/dx 4, see test_mg_and_morris_interior_limits...) is already felt.
    # Tolerance 0.3 covers that; the coarse levels (kh ~ 1.3) make the all-resolution fit 1.84-1.94.
    lo = _finest(quick["local_order"].sel(**_box(quick, operator=op, field=field, hdx=4.0)))
    assert abs(lo - 2.0) < 0.3


def test_floor_reached_at_small_hdx_and_falls_as_hdx_rises(quick):
    # Claim 1 (Quinlan et al. 2006): at h/dx = 1 the plain gradient saturates (measured local
    # order 0.08 at the finest pair) on a floor of 0.108 (2.4 % of |grad p|); the floor falls as
    # h/dx rises: at fixed h the error falls as (h/dx)^-1.33 (lattice), and the I4 floor falls
    # from 3.4e-2 (h/dx 1) to 6e-6 (h/dx 4).
    e = quick["error"].sel(**_box(quick, operator="grad-plain", field="p-even"))
    lo = quick["local_order"].sel(**_box(quick, operator="grad-plain", field="p-even"))
    assert _finest(lo.sel(hdx=1.0)) < 0.5
    assert _finest(e.sel(hdx=1.0)) > 5 * _finest(e.sel(hdx=2.0))
    fl = quick["floor"].sel(**_box(quick, operator="grad-plain", field="p-even"))
    assert float(fl.sel(hdx=1.0)) > 10 * float(fl.sel(hdx=2.0))
    assert float(quick["order_fixed_h"].sel(**_box(quick, operator="grad-plain", field="p-even"))) < -1.0
    i4 = quick["error"].sel(**_box(quick, operator="I4", field="none"))
    assert _finest(i4.sel(hdx=1.0)) > _finest(i4.sel(hdx=2.0)) > _finest(i4.sel(hdx=4.0))
    # the renormalised gradient has no dx/h floor on a lattice: still O(h^2) at h/dx = 1
    lo_r = _finest(quick["local_order"].sel(**_box(quick, operator="grad-renorm", field="p-even", hdx=1.0)))
    assert abs(lo_r - 2.0) < 0.1


def test_hamiltonian_gradient_polluted_beyond_one_support(quick):
    # Not in the lecture: with the summation density of scheme 1 the Hamiltonian gradient is
    # wrong one more support deep, because the neighbours j in the surface layer carry the
    # underestimated rho_j (p_j / rho_j^2). In the slab "interior" (deeper than one support) its
    # max error does not converge (measured order -0.08 at h/dx 2) while the symmetric form
    # with V_j = m_j / rho0 converges at O(h^2) (measured 1.79).
    inner = dict(particle_set="slab", layout="lattice", kernel=K_NAME, region="interior", norm="linf",
                 field="p-even", hdx=2.0)
    assert float(quick["order"].sel(**inner, operator="grad-ham")) < 0.5
    assert float(quick["order"].sel(**inner, operator="grad-sym")) > 1.5


def test_viscous_floor_is_the_eta_bias_not_dx_over_h(quick, kernel):
    # Contradicts claim 1 for the operators as the schemes use them: with eta^2 = 0.01 h^2 the
    # Laplacian/viscous error floors at delta |lap p| (RMS k^2 = 39.5 for p-even, delta = 1.63 %:
    # 0.643) whatever h/dx; measured 0.629 (h/dx 2) and 0.766 (h/dx 4, still some h^2 left).
    # Tolerance 25 %: the remaining O(h^2) and dx/h parts at the finest resolution.
    pred = cs.eta_bias(kernel) * cs.K_WAVE**2
    for hdx in (2.0, 4.0):
        e = _finest(quick["error"].sel(**_box(quick, operator="laplacian", field="p-even", hdx=hdx)))
        assert pred * 0.9 < e < pred * 1.25
        e0 = _finest(quick["error"].sel(**_box(quick, operator="laplacian-eta0", field="p-even", hdx=hdx)))
        # with eta = 0 the floor is gone down to the dx/h floor (measured ratios 0.10 at h/dx 2,
        # where the lattice floor is 0.033, and 0.015 at h/dx 4)
        assert e0 < 0.2 * e


def test_perturbed_lattice_zeroth_order_inconsistent_forms_grow_as_one_over_h(quick):
    # On a perturbed lattice the forms that are not zeroth-order consistent (symmetric and
    # Hamiltonian gradients, Laplacian, viscous sums, I2) pick up eps (dx/h)^2 / h: at fixed
    # h/dx they grow as 1/h (order -1; measured -0.79 for grad-sym at h/dx 2, where the h^2 part
    # still shows at the coarse end; -1.03 at h/dx 1), the plain form floors and the renormalised
    # one stays O(h^2). Along h ~ dx^(1 - eps) the order is 2 eps/(1 - eps) - 1 = 1 for eps = 1/2
    # (measured 0.95); tolerance 0.3 for pre-asymptotic levels.
    sel = _box(quick, layout="perturbed")
    assert float(quick["order"].sel(**sel, operator="grad-sym", field="p-even", hdx=1.0)) < -0.8
    assert float(quick["order"].sel(**sel, operator="I2", field="none", hdx=2.0)) == pytest.approx(-1.0, abs=0.15)
    assert float(quick["order"].sel(**sel, operator="grad-renorm", field="p-even", hdx=2.0)) > 1.7
    oe = float(quick["order_eps"].sel(**sel, operator="grad-sym", field="p-even", eps=0.5))
    assert abs(oe - 1.0) < 0.3


# ------------------------------------------------------------------ claim 2: kernel moments


def test_kernel_moments_inside_and_at_the_surface(quick):
    # I2 vanishes inside a lattice to round-off (point symmetry of the neighbourhood).
    assert float(quick["error"].sel(**_box(quick, norm="linf", operator="I2", field="none")).max()) < 1e-9
    for set_name in ("slab", "disc"):
        s = _surface(quick, set_name)
        # I2 ~ 1/h in the surface layer: at fixed h/dx the truncated neighbourhood is the same
        # at every resolution, so the order is -1 to round-off on the slab (measured -1.000).
        assert float(quick["order"].sel(**s, operator="I2", field="none")) == pytest.approx(-1.0, abs=0.05)
        # The issue says I4 also grows as O(1/h) at the surface; it does not: I4 is
        # dimensionless (sum r_ji (x) grad W V_j ~ h * 1/h), so it is O(1) there (measured
        # order 0.000 on the slab, 0.007 on the disc; value 0.59 and 0.71).
        assert abs(float(quick["order"].sel(**s, operator="I4", field="none"))) < 0.1
        assert 0.3 < _finest(quick["error"].sel(**s, operator="I4", field="none")) < 1.0


# ------------------------------------------------------------------ claim 3: divergence


def test_divergence_pointwise_inconsistent_but_weakly_first_order(quick):
    for set_name in ("slab", "disc"):
        # pointwise: an O(1) error in the surface layer (order ~0; measured -0.02 and 0.05)
        o = float(quick["order"].sel(**_surface(quick, set_name), operator="div", field="u-even"))
        assert abs(o) < 0.3
        # integrated: |sum V p <div u> - int p div u| is O(h) or better. Measured 1.26-1.52 for
        # h/dx >= 2 (the interior O(h^2) part still weighs in); at h/dx = 1 the interior dx/h floor
        # (integrated over the volume) dominates and the order is ~0.5.
        for hdx in (2.0, 4.0):
            wo = float(quick["weak_div_order"].sel(particle_set=set_name, layout="lattice", kernel=K_NAME, hdx=hdx))
            assert wo > 0.9
    # sum V p <div u> = -sum V u . <grad p>_sym exactly (antisymmetric/symmetric pair), and the
    # exact integrals satisfy int p div u = oint p u.n - int u.grad p
    assert float(np.nanmax(np.abs(quick["weak_div_sph"] - quick["weak_div_by_parts"]))) < 1e-10
    resid = quick["weak_div_exact"] - quick["weak_div_boundary"] + quick["weak_div_volume"]
    assert float(np.nanmax(np.abs(resid))) < 1e-10


# ------------------------------------------------------------------ claim 4: interior viscous limits


def test_mg_tends_to_lap_plus_two_grad_div_and_morris_to_lap(quick):
    box = _box(quick, hdx=4.0)
    mg = _finest(quick["error"].sel(**box, operator="mg-eta0", field="u-even"))
    mg_vs_lap = _finest(quick["error"].sel(**box, operator="mg-vs-lap", field="u-even"))
    # MG converges to mu lap u + 2 mu grad div u (order checked above) and not to mu lap u: the
    # error against lap u stays 2 RMS|grad div u| = 2 k^2 = 79 (measured 76.5; the 3 % gap is the
    # eta bias), far above MG's own error (0.15).
    assert mg_vs_lap == pytest.approx(2 * cs.K_WAVE**2, rel=0.06)
    assert mg_vs_lap > 100 * mg
    # for a divergence-free field both limits coincide
    assert np.allclose(quick["error"].sel(**box, operator="mg-vs-lap", field="u-shear"),
                       quick["error"].sel(**box, operator="mg", field="u-shear"), equal_nan=True)


# ------------------------------------------------------------------ claim 5: viscous terms at the surface


def test_viscous_terms_at_the_free_surface(quick):
    s = _surface(quick, "slab")
    order = lambda op, f: float(quick["order"].sel(**s, operator=op, field=f))
    # du/dn != 0: both O(1/h) (measured -1.01..-1.08)
    for f in ("u-odd", "u-potential"):
        assert order("mg", f) == pytest.approx(-1.0, abs=0.15)
        assert order("morris", f) == pytest.approx(-1.0, abs=0.15)
    # grad u = 0 on the surface: both bounded (measured 0.04, 0.05)
    assert abs(order("mg", "u-shear")) < 0.2
    assert abs(order("morris", "u-shear")) < 0.2
    # du/dn = 0 but du/dx != 0 (u-even): Morris is bounded (its surface term is 2 (I2 . grad) u,
    # I2 normal to the surface), as the lecture says; MG is NOT: its surface term is the third
    # kernel moment contracted with the strain rate, M_yxx du_x/dx + M_yyy du_y/dy, which the
    # tangential derivative keeps O(1/h) (measured -0.87; the contradiction is the measurement).
    assert abs(order("morris", "u-even")) < 0.2
    assert order("mg", "u-even") < -0.7


# ------------------------------------------------------------------ claim 6: integrated viscous power


def test_integrated_dissipation_ratio_on_the_disc(quick, kernel):
    r = quick["integrated_dissipation_ratio"]
    assert set(r.dims) == {"viscosity", "resolution"}
    assert list(r["viscosity"].values) == ["mg", "morris", "espanol-revenga"]  # sets.VISCOSITIES
    mg, morris = r.sel(viscosity="mg"), r.sel(viscosity="morris")
    # MG -> 1, Morris -> 1/2 (|grad u|^2 = 2 A^2 = half of 2 D:D = 4 A^2). At the finest quick
    # resolution (160, h = 0.0125): measured 1.0144 and 0.4887. The h -> 0 limit on a lattice is
    # not exactly 1 and 1/2 but the infinite-lattice density (lattice_dissipation_limit: 1.022
    # and 0.4925 at h/dx 2, i.e. the eta bias -1.6 % and, for MG, the lattice's fourth-moment
    # anisotropy +3.9 %); the extrapolation (straight line in h, the surface deficit being O(h))
    # must land on it within 0.5 % (measured 1.0226 and 0.4928).
    assert _finest(mg) == pytest.approx(1.0, abs=0.05)
    assert _finest(morris) == pytest.approx(0.5, abs=0.025)
    assert np.all(np.diff(morris.dropna("resolution").values) > 0)  # deficit shrinks with h
    for v in ("mg", "morris"):
        lim = float(quick["dissipation_ratio_limit"].sel(viscosity=v, particle_set="disc", layout="lattice",
                                                         kernel=K_NAME, field="u-strain", hdx=2.0))
        lat = cs.lattice_dissipation_limit(kernel, 2.0, v)
        assert lim == pytest.approx(lat, rel=0.005)
    # Morris matches mu int |grad u|^2 (finest 0.977: the O(h) deficit and the eta bias)
    th = _finest(quick["dissipation_ratio_theory"].sel(viscosity="morris", particle_set="disc", layout="lattice",
                                                       kernel=K_NAME, field="u-strain", hdx=2.0))
    assert th == pytest.approx(1.0, abs=0.04)
    # rigid rotation: MG dissipates nothing, Morris dissipates mu int |grad u|^2 (spurious)
    rot = dict(particle_set="disc", layout="lattice", kernel=K_NAME, field="u-rotation", hdx=2.0)
    assert float(np.abs(quick["viscous_power"].sel(viscosity="mg", **rot)).max()) == 0.0
    assert _finest(quick["dissipation_ratio_theory"].sel(viscosity="morris", **rot)) == pytest.approx(1.0, abs=0.04)


def test_integrated_dissipation_on_the_slab(quick):
    # Potential wave mode on the slab: MG -> 2 mu D:D, Morris -> half. Extrapolated measured
    # 0.979 and 0.489 (h/dx 2): 1 - delta = 0.984 up to the lattice terms; tolerance 3 %.
    sl = dict(particle_set="slab", layout="lattice", kernel=K_NAME, field="u-potential", hdx=2.0)
    assert float(quick["dissipation_ratio_limit"].sel(viscosity="mg", **sl)) == pytest.approx(1.0, abs=0.03)
    assert float(quick["dissipation_ratio_limit"].sel(viscosity="morris", **sl)) == pytest.approx(0.5, abs=0.015)
    # with div u != 0 (u-even) MG dissipates 2 mu D:D + mu (div u)^2 (bulk viscosity mu),
    # measured 0.974 of it at the finest resolution, 1.42 of 2 mu D:D alone
    ue = dict(sl, field="u-even")
    assert _finest(quick["dissipation_ratio_theory"].sel(viscosity="mg", **ue)) == pytest.approx(1.0, abs=0.05)
    assert float(quick["dissipation_ratio_limit"].sel(viscosity="mg", **ue)) > 1.3


# ------------------------------------------------------------------ dataset, table, command line


def test_dataset_layout_and_netcdf_roundtrip(quick, tmp_path):
    for dim in ("operator", "field", "kernel", "hdx", "resolution", "region", "norm", "particle_set", "layout"):
        assert dim in quick["error"].dims
    for v in ("order", "floor", "order_fixed_h", "order_eps", "weak_div_order", "dissipation_ratio_limit"):
        assert v in quick
    path = tmp_path / "c.nc"
    cs.write_study(quick, path)
    from sphverify.io import read_dataset

    back = read_dataset(path)
    np.testing.assert_array_equal(back["error"].values, quick["error"].values)
    assert list(back["integrated_dissipation_ratio"].dims) == ["viscosity", "resolution"]
    assert [p.name for p in tmp_path.iterdir()] == ["c.nc"]  # no temporary left behind


def test_quick_study_work_is_bounded(quick):
    # The quick study is part of the fast suite, so its work is bounded, not its wall time (a
    # 60 s bound failed at 61.5 s under load; 8.5-9 s warm on 2 busy cores was measured): the
    # configurations it evaluates and the largest particle set it builds, both fixed by
    # QUICK_PLAN (measured: 82 configurations, largest set 80,452 particles; 88 s wall at a
    # load of 13 on 2 cores). A heavier quick plan fails here, whatever the machine.
    assert quick.attrs["n_configurations"] <= 82
    assert np.nanmax(quick["n_particles"].values) <= 80_452


def test_claims_table(quick):
    table = cs.claims_table(quick)
    rows = [line for line in table.splitlines()
            if line.startswith("| ") and not line.startswith(("| claim", "| ---"))]
    assert {r.split("|")[1].strip() for r in rows} == {"1", "2", "3", "4", "5", "6"}
    for r in rows:
        assert len(r.replace("\\|", "").split("|")) == 7  # five cells, escaped bars kept inside
    # verdicts are computed, and every row names a registry entry with a checkable source
    from sphverify.claims import CLAIMS, validate

    assert "PASS" in table and "n/a" not in table
    rows = cs.claim_rows(quick)
    assert {r["verdict"] for r in rows} <= {"PASS", "FAIL"}
    for r in rows:
        assert r["id"] in CLAIMS and not validate(CLAIMS[r["id"]]), r["id"]
        assert r["source"] == CLAIMS[r["id"]].source
    # the restated rows test what their source says (measured on the quick study 2026-12-19:
    # I4 at the surface order 0 / 0.59, Morris rotation 0.977 of 2 mu pi R^2, MG with div u != 0
    # 0.974 of int (2 mu D:D + mu (div u)^2), perturbed sym -0.79 / I2 -1.01)
    by_id = {}
    for r in rows:
        by_id.setdefault(r["id"], []).append(r["verdict"])
    for cid in ("cons.I4-surface", "cons.morris-rotation", "cons.mg-power-divergent", "cons.perturbed",
                "cons.slab-interior", "cons.viscous-surface-tangential", "cons.eta-floor"):
        assert by_id[cid] and set(by_id[cid]) == {"PASS"}, (cid, by_id.get(cid))


def test_cli_writes_dataset_and_table(quick, tmp_path, monkeypatch, capsys):
    # the handler, registered through add_cli, with the study replaced by the fixture's result
    import argparse

    monkeypatch.setattr(cs, "run_consistency_study", lambda quick=False, progress=None: quick_ds)
    quick_ds = quick.copy()
    parser = argparse.ArgumentParser(prog="sphverify")
    cs.add_cli(parser.add_subparsers(dest="command"))
    out, table = tmp_path / "study.nc", tmp_path / "claims.md"
    args = parser.parse_args(["consistency", "--quick", "--out", str(out), "--table", str(table), "--quiet"])
    assert args.handler(args) == 0
    assert out.is_file() and table.read_text().startswith("Operator consistency study")
    assert cs.cli_main(["--quick", "--out", str(tmp_path / "b.nc"), "--quiet"]) == 0
    assert (tmp_path / "b.md").is_file()
    assert "| claim |" in capsys.readouterr().out


# ------------------------------------------------------------------ the full study (make verify)


@pytest.mark.verify
def test_full_study_claims_all_kernels():
    ds = cs.run_consistency_study(quick=False)
    # no wall-clock bound: the study's time depends on the machine's load (it is recorded in
    # ds.attrs["wall_time_s"]); its work is bounded by the sweep's fixed coordinates
    for k in ds["kernel"].values:
        box = dict(particle_set="box", layout="lattice", kernel=k, region="interior", norm="l2", hdx=4.0)
        for op, f in (("grad-plain", "p-even"), ("grad-renorm", "p-even"), ("div", "u-even"),
                      ("laplacian-eta0", "p-even"), ("morris-eta0", "u-even")):
            # theory 2; measured 1.95-1.99 at the finest pair for every kernel
            assert abs(_finest(ds["local_order"].sel(**box, operator=op, field=f)) - 2.0) < 0.3
        s = dict(particle_set="slab", layout="lattice", kernel=k, region="surface", norm="linf", hdx=2.0)
        assert float(ds["order"].sel(**s, operator="I2", field="none")) == pytest.approx(-1.0, abs=0.05)
        assert float(ds["order"].sel(**s, operator="morris", field="u-odd")) == pytest.approx(-1.0, abs=0.15)
        assert abs(float(ds["order"].sel(**s, operator="morris", field="u-even"))) < 0.2
        for v in ("mg", "morris"):
            lim = float(ds["dissipation_ratio_limit"].sel(viscosity=v, particle_set="disc", layout="lattice",
                                                          kernel=k, field="u-strain", hdx=2.0))
            assert lim == pytest.approx(cs.lattice_dissipation_limit(cs.KERNELS[k](), 2.0, v), rel=0.01)
