"""Fits (orders, floors, extrapolation) and the consistency study itself: the plan, the sweeps
and the dataset they assemble."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
import numpy as np
from solver.kernels import KERNELS, Kernel

from .sets import DIM, DISC_RADIUS, ETA2_FACTOR, FIELD_NAMES, K_WAVE, NORMS, OPERATORS, REGIONS, SCALAR_FIELDS, SLAB_DEPTH, VECTOR_FIELDS, VISCOSITIES, estimated_pairs
from .operators import ALL_OPERATORS, Evaluation, evaluate_configuration


def fitted_order(x, e) -> float:
    """Least-squares slope of ``log e`` against ``log x`` over the finite positive points
    (NaN with fewer than two): ``e ~ x^order``."""
    x = np.asarray(x, float)
    e = np.asarray(e, float)
    ok = np.isfinite(x) & np.isfinite(e) & (e > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(x[ok]), np.log(e[ok]), 1)[0])


def local_orders(x, e) -> np.ndarray:
    """Slopes between consecutive valid points, stored at the later point (NaN elsewhere)."""
    x = np.asarray(x, float)
    e = np.asarray(e, float)
    out = np.full(len(x), np.nan)
    idx = [i for i in range(len(x)) if np.isfinite(x[i]) and np.isfinite(e[i]) and e[i] > 0]
    for a, b in zip(idx[:-1], idx[1:]):
        out[b] = math.log(e[b] / e[a]) / math.log(x[b] / x[a])
    return out


def floor_fit(h, e):
    """Quinlan et al. (2006): ``e ~ a h^2 + c`` at fixed h/dx, the floor ``c`` set by dx/h.
    Non-negative least squares on the relative residuals ``(a h^2 + c) / e - 1``; returns
    ``(a, c)`` (NaN with fewer than three points)."""
    from scipy.optimize import nnls

    h = np.asarray(h, float)
    e = np.asarray(e, float)
    ok = np.isfinite(h) & np.isfinite(e) & (e > 0)
    if ok.sum() < 3:
        return math.nan, math.nan
    A = np.column_stack([h[ok] ** 2 / e[ok], 1.0 / e[ok]])
    (a, c), _ = nnls(A, np.ones(ok.sum()))
    return float(a), float(c)


def linear_extrapolation(h, r, n_last=3) -> float:
    """``r(h -> 0)`` from a straight line ``r = r0 + c h`` through the ``n_last`` finest valid
    points (the integrated surface errors are O(h))."""
    h = np.asarray(h, float)
    r = np.asarray(r, float)
    ok = np.isfinite(h) & np.isfinite(r)
    if ok.sum() < 2:
        return math.nan
    order = np.argsort(h[ok])[:n_last]
    return float(np.polyfit(h[ok][order], r[ok][order], 1)[1])


def eta_bias(kernel: Kernel, eta2_factor=ETA2_FACTOR) -> float:
    """Relative bias of the regularised second-derivative operators in the continuum limit:
    the Morris and MG sums carry ``r^2 / (r^2 + eta^2)``, so they tend to ``(1 - delta)`` times
    their targets with ``delta = 1 - int F q^5/(q^2 + eta^2/h^2) dq / int F q^3 dq``,
    ``F = f'(q)/q`` (2D: radial weight q, second moments q^2, d-independent ratio)."""
    from scipy.integrate import quad

    F = kernel.dshape_over_q.py_func
    s = kernel.support
    num = quad(lambda q: F(q) * q**5 / (q * q + eta2_factor), 0.0, s, limit=200)[0]
    den = quad(lambda q: F(q) * q**3, 0.0, s, limit=200)[0]
    return 1.0 - num / den


def lattice_dissipation_limit(kernel: Kernel, hdx: float, viscosity: str,
                              strain=((1.0, 0.0), (0.0, -1.0)), eta2_factor=ETA2_FACTOR) -> float:
    """Interior viscous power density of a linear field ``u = E r`` on an infinite square
    lattice, over the exact density ``2 D:D``: the h -> 0 limit of ``dissipation_ratio`` on a
    lattice set (the surface adds an O(h) deficit). Pairwise-symmetrised sums (``u_ij = E r_ij``):
    MG ``-(d+2) sum_j V_j F (r.E.r)^2 / (r^2 + eta^2)``, Morris
    ``-sum_j V_j F r^2 |E r|^2 / (r^2 + eta^2)``, ``F = sigma/h^(d+2) f'(q)/q``. It differs
    from the continuum value (``(1 - eta_bias)`` times ``2 D:D + (div u)^2`` for MG, ``|grad u|^2``
    for Morris) by the lattice's anisotropy error, which falls as h/dx grows."""
    E = np.asarray(strain, float)
    dx = 1.0
    h = hdx * dx
    m = int(math.ceil(kernel.support * hdx)) + 1
    g = np.arange(-m, m + 1) * dx
    X, Y = np.meshgrid(g, g, indexing="ij")
    r = np.column_stack([X.ravel(), Y.ravel()])
    r2 = np.einsum("ia,ia->i", r, r)
    r, r2 = r[r2 > 0], r2[r2 > 0]
    F = kernel.grad_factor(np.sqrt(r2), h)
    eta2 = eta2_factor * h * h
    Er = r @ E.T
    D = 0.5 * (E + E.T)
    exact = 2.0 * np.sum(D * D)
    if viscosity == "mg":
        rEr = np.einsum("ia,ia->i", r, Er)
        density = -(DIM + 2) * np.sum(dx * dx * F * rEr**2 / (r2 + eta2))
    else:
        density = -np.sum(dx * dx * F * r2 * np.einsum("ia,ia->i", Er, Er) / (r2 + eta2))
    return float(density / exact)


@dataclass(frozen=True)
class StudyPlan:
    """What the study sweeps. Sweep A: ``resolutions`` at each fixed ``hdx`` (h = hdx /
    resolution); sweep B: ``hdx_fixed_h`` at ``h = fixed_h`` (resolution = hdx / h, integer);
    sweep C: ``h ~ dx^(1 - eps)``, i.e. ``hdx = eps_hdx0 (resolution / eps_resolutions[0])^eps``.
    Configurations whose neighbour rows would exceed ``max_pairs`` pairs, or finer than the
    set's entry in ``max_resolution``, are skipped (NaN): the finest level serves the box's
    interior floors, the surface claims saturate earlier, and the full study must stay within
    five minutes on two cores."""

    kernels: tuple = tuple(KERNELS)
    sets: tuple = ("box", "slab", "disc")
    layouts: tuple = ("lattice", "perturbed")
    hdx: tuple = (1.0, 1.5, 2.0, 3.0, 4.0)
    resolutions: tuple = (20, 40, 80, 160, 320)
    fixed_h: float = 1.0 / 40.0
    hdx_fixed_h: tuple = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0)
    fixed_h_sets: tuple = ("box",)
    eps: tuple = (1.0 / 3.0, 0.5)
    eps_resolutions: tuple = (20, 40, 80, 160)
    eps_hdx0: float = 1.0
    eps_sets: tuple = ("box",)
    eta0_sets: tuple = ("box",)
    perturbation: float = 0.1
    seed: int = 0
    max_pairs: float = 1.6e7
    max_resolution: tuple = (("box", 320), ("slab", 160), ("disc", 160))
    dissipation_kernel: str = "wendland-c2"
    dissipation_hdx: float = 2.0


FULL_PLAN = StudyPlan()


QUICK_PLAN = StudyPlan(
    kernels=("wendland-c2",),
    hdx=(1.0, 2.0, 4.0),
    resolutions=(20, 40, 80, 160),
    hdx_fixed_h=(1.0, 1.5, 2.0, 3.0),
    eps=(0.5,),
    eps_resolutions=(20, 40, 80),
    max_pairs=5.5e6,
)


def _feasible(set_name, resolution, hdx, kernel, plan) -> bool:
    if hdx < kernel.min_hdx:
        return False
    if resolution > dict(plan.max_resolution).get(set_name, math.inf):
        return False
    if estimated_pairs(set_name, resolution, hdx, kernel) > plan.max_pairs:
        return False
    support = kernel.support * hdx / resolution
    if set_name == "box" and support >= 0.5:
        return False
    if set_name == "slab" and round(SLAB_DEPTH * resolution) / resolution <= 2.0 * support + 1.0 / resolution:
        return False
    if set_name == "disc" and support >= 0.5 * DISC_RADIUS:
        return False
    return True


def eps_hdx(plan: StudyPlan, eps: float, resolution: int) -> float:
    """h/dx of sweep C: ``h = c dx^(1 - eps)`` means ``h/dx`` grows as ``resolution^eps``."""
    return plan.eps_hdx0 * (resolution / plan.eps_resolutions[0]) ** eps


def _error_block(ev: Evaluation | None) -> np.ndarray:
    """(operator, field, region, norm) array of one evaluation."""
    out = np.full((len(ALL_OPERATORS), len(FIELD_NAMES), len(REGIONS), len(NORMS)), np.nan)
    if ev is not None:
        for (op, fname), v in ev.errors.items():
            out[ALL_OPERATORS.index(op), FIELD_NAMES.index(fname)] = v
    return out


def run_consistency_study(quick=False, plan: StudyPlan | None = None, progress=None):
    """Run the study and return one ``xarray.Dataset`` (see the module docstring and the
    variables' ``description`` attributes). ``quick`` selects the reduced plan of the fast
    test suite; ``progress`` is an optional callable receiving one line per configuration."""
    plan = plan or (QUICK_PLAN if quick else FULL_PLAN)
    t_start = time.perf_counter()
    kernels = {name: KERNELS[name]() for name in plan.kernels}
    S, L, Kn = plan.sets, plan.layouts, plan.kernels
    nA = (len(S), len(L), len(Kn))
    err_a = np.full(nA + (len(ALL_OPERATORS), len(FIELD_NAMES), len(REGIONS), len(NORMS),
                          len(plan.hdx), len(plan.resolutions)), np.nan)
    err_b = np.full(nA + err_a.shape[3:7] + (len(plan.hdx_fixed_h),), np.nan)
    err_c = np.full(nA + err_a.shape[3:7] + (len(plan.eps), len(plan.eps_resolutions)), np.nan)
    n_part = np.full((len(S), len(L), len(plan.resolutions)), np.nan)
    integ_names = ("weak_div_sph", "weak_div_by_parts", "p_div_u", "boundary", "u_grad_p")
    integ = {k: np.full(nA + (len(plan.hdx), len(plan.resolutions)), np.nan) for k in integ_names}
    power = np.full((len(VISCOSITIES),) + nA + (len(FIELD_NAMES), len(plan.hdx), len(plan.resolutions)), np.nan)
    exact_names = ("2DD", "grad2", "div2")
    exact = {k: np.full((len(S), len(FIELD_NAMES), len(plan.resolutions)), np.nan) for k in exact_names}
    seconds = 0.0
    n_config = 0

    def log(msg):
        if progress is not None:
            progress(msg)

    def run(si, li, kname, res, hdx, integrate):
        nonlocal seconds, n_config
        kernel = kernels[kname]
        if not _feasible(S[si], res, hdx, kernel, plan):
            return None
        ev = evaluate_configuration(S[si], L[li], res, hdx, kernel, plan.perturbation, plan.seed,
                                    with_eta0=S[si] in plan.eta0_sets, integrate=integrate)
        seconds += ev.seconds
        n_config += 1
        log(f"{S[si]:5s} {L[li]:9s} {kname:15s} res {res:4d} hdx {hdx:5.3g} n {ev.n_particles:7d} "
            f"{ev.seconds:6.2f} s")
        return ev

    for si, li, ki in np.ndindex(*nA):
        kname = Kn[ki]
        for hi, hdx in enumerate(plan.hdx):
            for ri, res in enumerate(plan.resolutions):
                ev = run(si, li, kname, res, hdx, integrate=True)
                if ev is None:
                    continue
                err_a[si, li, ki, ..., hi, ri] = _error_block(ev)
                n_part[si, li, ri] = ev.n_particles
                for k in integ_names:
                    if k in ev.integrated:
                        integ[k][si, li, ki, hi, ri] = ev.integrated[k]
                for key, val in ev.integrated.items():
                    if isinstance(key, tuple) and key[0] == "power":
                        power[VISCOSITIES.index(key[1]), si, li, ki, FIELD_NAMES.index(key[2]), hi, ri] = val
                    elif isinstance(key, tuple) and key[0] in exact_names:
                        exact[key[0]][si, FIELD_NAMES.index(key[1]), ri] = val
        if S[si] in plan.fixed_h_sets:
            for bi, hdx in enumerate(plan.hdx_fixed_h):
                res = int(round(hdx / plan.fixed_h))
                ev = run(si, li, kname, res, hdx, integrate=False)
                if ev is not None:
                    err_b[si, li, ki, ..., bi] = _error_block(ev)
        if S[si] in plan.eps_sets:
            for ei, eps in enumerate(plan.eps):
                for ci, res in enumerate(plan.eps_resolutions):
                    ev = run(si, li, kname, res, eps_hdx(plan, eps, res), integrate=False)
                    if ev is not None:
                        err_c[si, li, ki, ..., ei, ci] = _error_block(ev)

    ds = _assemble(plan, err_a, err_b, err_c, n_part, integ, power, exact, kernels)
    ds.attrs["evaluation_seconds"] = seconds
    ds.attrs["n_configurations"] = n_config
    ds.attrs["wall_time_s"] = time.perf_counter() - t_start
    ds.attrs["quick"] = int(bool(quick))
    return ds


def _assemble(plan, err_a, err_b, err_c, n_part, integ, power, exact, kernels):
    """The study's Dataset: raw errors of the three sweeps, integrated quantities, fits."""
    import json

    import xarray as xr

    hdx = np.array(plan.hdx, float)
    res = np.array(plan.resolutions, float)
    h = hdx[:, None] / res[None, :]
    coords = {
        "particle_set": list(plan.sets), "layout": list(plan.layouts), "kernel": list(plan.kernels),
        "operator": list(ALL_OPERATORS), "field": list(FIELD_NAMES), "region": list(REGIONS),
        "norm": list(NORMS), "hdx": hdx, "resolution": res, "viscosity": list(VISCOSITIES),
        "hdx_fixed_h": np.array(plan.hdx_fixed_h, float), "eps": np.array(plan.eps, float),
        "eps_level": np.arange(len(plan.eps_resolutions)),
    }
    base = ("particle_set", "layout", "kernel", "operator", "field", "region", "norm")
    ds = xr.Dataset(coords=coords)
    ds = ds.assign_coords(
        h=(("hdx", "resolution"), h),
        resolution_fixed_h=("hdx_fixed_h", np.round(np.array(plan.hdx_fixed_h) / plan.fixed_h)),
        resolution_eps=("eps_level", np.array(plan.eps_resolutions, float)),
        hdx_eps=(("eps", "eps_level"), np.array([[eps_hdx(plan, e, r) for r in plan.eps_resolutions] for e in plan.eps]).reshape(len(plan.eps), len(plan.eps_resolutions))),
    )
    ds = ds.assign_coords(h_eps=ds["hdx_eps"] / ds["resolution_eps"])

    coord_attrs = {
        "particle_set": "particle set", "layout": "particle layout", "kernel": "smoothing kernel",
        "operator": "SPH operator", "field": "test field", "region": "region of the set the error is reduced over",
        "norm": "norm over the region", "hdx": "smoothing length over spacing h/dx",
        "resolution": "particles per unit length (domain length 1)", "viscosity": "viscous term",
        "hdx_fixed_h": "h/dx of sweep B (fixed h)", "eps": "exponent eps of sweep C, h ~ dx^(1 - eps)",
        "eps_level": "refinement level of sweep C", "h": "smoothing length (domain length 1)",
        "resolution_fixed_h": "particles per unit length of sweep B", "resolution_eps": "particles per unit length of sweep C",
        "hdx_eps": "h/dx of sweep C", "h_eps": "smoothing length of sweep C (domain length 1)",
    }
    for name, long_name in coord_attrs.items():
        ds[name].attrs.update(long_name=long_name, units="1")  # lengths in the unit domain: dimensionless

    def var(name, dims, data, description, units="1"):
        ds[name] = (dims, data)
        ds[name].attrs.update(long_name=description, description=description, units=units)

    var("error", base + ("hdx", "resolution"), err_a,
        "absolute operator error, per particle the Euclidean norm (Frobenius for I4), reduced "
        "over the region as RMS (l2) or max (linf); sweep A: h -> 0 at fixed h/dx", "field units")
    var("error_fixed_h", base + ("hdx_fixed_h",), err_b,
        f"as error, sweep B: h/dx up at fixed h = {plan.fixed_h:g}", "field units")
    var("error_eps", base + ("eps", "eps_level"), err_c,
        "as error, sweep C: h ~ dx^(1 - eps)", "field units")
    var("n_particles", ("particle_set", "layout", "resolution"), n_part, "particles in the set")

    # fits of sweep A (per hdx, against h)
    order = np.full(err_a.shape[:-1], np.nan)
    local = np.full(err_a.shape, np.nan)
    floor_a = np.full(err_a.shape[:-1], np.nan)
    floor_c = np.full(err_a.shape[:-1], np.nan)
    for idx in np.ndindex(*err_a.shape[:-2]):
        for hi in range(len(hdx)):
            e = err_a[idx + (hi,)]
            if np.isfinite(e).sum() < 2:
                continue
            order[idx + (hi,)] = fitted_order(h[hi], e)
            local[idx + (hi,)] = local_orders(h[hi], e)
            floor_a[idx + (hi,)], floor_c[idx + (hi,)] = floor_fit(h[hi], e)
    var("order", base + ("hdx",), order,
        "fitted order p of error ~ h^p at fixed h/dx (least-squares slope over the resolutions)")
    var("local_order", base + ("hdx", "resolution"), local,
        "slope between this resolution and the previous one (0 once the dx/h floor is reached)")
    var("floor", base + ("hdx",), floor_c,
        "c of the fit error ~ a h^2 + c (Quinlan et al. 2006: the floor set by dx/h)", "field units")
    var("floor_coefficient", base + ("hdx",), floor_a, "a of the fit error ~ a h^2 + c")

    order_b = np.full(err_b.shape[:-1], np.nan)
    for idx in np.ndindex(*err_b.shape[:-1]):
        order_b[idx] = fitted_order(np.array(plan.hdx_fixed_h), err_b[idx])
    var("order_fixed_h", base, order_b, "fitted slope of log error against log(h/dx) at fixed h")
    order_c = np.full(err_c.shape[:-1], np.nan)
    for idx in np.ndindex(*err_c.shape[:-1]):
        order_c[idx] = fitted_order(ds["h_eps"].values[idx[-1]], err_c[idx])
    var("order_eps", base + ("eps",), order_c, "fitted order p of error ~ h^p along h ~ dx^(1-eps)")

    # weak divergence
    dims_i = ("particle_set", "layout", "kernel", "hdx", "resolution")
    var("weak_div_sph", dims_i, integ["weak_div_sph"], "sum_i V_i p_i <div u>_i (p-even, u-even)")
    var("weak_div_by_parts", dims_i, integ["weak_div_by_parts"],
        "-sum_i V_i u_i . <grad p>_i (symmetric gradient); equals weak_div_sph to round-off")
    var("weak_div_exact", dims_i, integ["p_div_u"], "int p div u dV over the set's domain")
    var("weak_div_boundary", dims_i, integ["boundary"], "boundary integral of p u . n over the set's boundary")
    var("weak_div_volume", dims_i, integ["u_grad_p"], "int u . grad p dV (exact = boundary - volume)")
    werr = np.abs(integ["weak_div_sph"] - integ["p_div_u"])
    var("weak_div_error", dims_i, werr, "|sum_i V_i p_i <div u>_i - int p div u dV|")
    wo = np.full(werr.shape[:-1], np.nan)
    for idx in np.ndindex(*werr.shape[:-1]):
        wo[idx] = fitted_order(h[idx[-1]], werr[idx])
    var("weak_div_order", dims_i[:-1], wo, "fitted order of weak_div_error against h")

    # viscous power
    dims_p = ("viscosity", "particle_set", "layout", "kernel", "field", "hdx", "resolution")
    var("viscous_power", dims_p, power, "P = -sum_i m_i u_i . visc_i (mu = rho0 = 1)")
    for k, desc in (("2DD", "int 2 D:D dV"), ("grad2", "int |grad u|^2 dV"), ("div2", "int (div u)^2 dV")):
        var(f"dissipation_{k.lower()}", ("particle_set", "field", "resolution"), exact[k], f"exact {desc}")
    ref = exact["2DD"][None, :, None, None, :, None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.abs(ref) > 1e-12, power / ref, np.nan)
    var("dissipation_ratio", dims_p, ratio, "viscous_power / int 2 mu D:D dV")
    # what each term dissipates in theory, by its limit: mu lap u + 2 mu grad div u, or mu lap u
    by_limit = {"lap u + 2 grad div u": exact["2DD"] + exact["div2"], "lap u": exact["grad2"]}
    theory = np.stack([by_limit[OPERATORS[v][1]] for v in VISCOSITIES])[:, :, None, None, :, None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio_theory = np.where(np.abs(theory) > 1e-12, power / theory, np.nan)
    var("dissipation_ratio_theory", dims_p, ratio_theory,
        "viscous_power over what each term dissipates in theory: int (2 mu D:D + mu (div u)^2) "
        "for MG (its limit mu lap u + 2 mu grad div u carries a bulk viscosity mu), "
        "mu int |grad u|^2 for Morris")
    lat = np.array([[[lattice_dissipation_limit(kernels[k], x, v) for x in plan.hdx] for k in plan.kernels]
                    for v in VISCOSITIES])
    var("dissipation_lattice_limit", ("viscosity", "kernel", "hdx"), lat,
        "u = (x, -y): interior power density on an infinite lattice over 2 mu D:D "
        "(the h -> 0 limit of dissipation_ratio on lattice sets)")
    lim = np.full(ratio.shape[:-1], np.nan)
    for idx in np.ndindex(*ratio.shape[:-1]):
        lim[idx] = linear_extrapolation(h[idx[-1]], ratio[idx])
    var("dissipation_ratio_limit", dims_p[:-1], lim,
        "dissipation_ratio extrapolated to h -> 0 (straight line in h through the 3 finest)")
    if "disc" in plan.sets and plan.dissipation_kernel in plan.kernels and plan.dissipation_hdx in plan.hdx:
        sel = ds["dissipation_ratio"].sel(particle_set="disc", layout=plan.layouts[0],
                                          kernel=plan.dissipation_kernel, field="u-strain",
                                          hdx=plan.dissipation_hdx)
        ds["integrated_dissipation_ratio"] = sel.drop_vars(["particle_set", "layout", "kernel", "field", "hdx", "h"])
        ds["integrated_dissipation_ratio"].attrs.update(
            long_name="integrated viscous power over int 2 mu D:D dV, disc", description=(f"disc, u = (x, -y): viscous power / int 2 mu D:D dV ({plan.layouts[0]}, "
                         f"{plan.dissipation_kernel}, h/dx = {plan.dissipation_hdx:g}); "
                         "theory: mg -> 1, morris -> 1/2"), units="1")
    var("eta_bias", ("kernel",), np.array([eta_bias(kernels[k]) for k in plan.kernels]),
        "continuum relative bias of the eta-regularised Laplacian/viscous operators (eta^2 = 0.01 h^2)")
    ds.attrs.update(
        title="sphverify operator consistency study",
        plan=json.dumps({k: v for k, v in plan.__dict__.items()}),
        fixed_h=plan.fixed_h, perturbation=plan.perturbation, seed=plan.seed,
        dissipation_hdx=plan.dissipation_hdx, dissipation_kernel=plan.dissipation_kernel,
        slab_depth=SLAB_DEPTH, disc_radius=DISC_RADIUS, wavenumber=K_WAVE, eta2_factor=ETA2_FACTOR,
        fields=json.dumps({f.name: f.description for f in SCALAR_FIELDS + VECTOR_FIELDS}),
        operators=json.dumps({k: v[1] for k, v in OPERATORS.items()}),
    )
    return ds
