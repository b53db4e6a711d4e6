"""The lecture's claims as structured rows with verdicts computed from a study dataset, and
the claims table."""
from __future__ import annotations

import math
import numpy as np

from .sets import K_WAVE


def _f(x, digits=3) -> str:
    """Compact number for the table."""
    if x is None or not np.isfinite(x):
        return "n/a"
    if abs(x) < 1e-12:
        return "0"
    if 1e-3 <= abs(x) < 1e4:
        return f"{x:.{digits}g}"
    return f"{x:.{max(digits - 1, 1)}e}"


def _pick_hdx(ds, preferred=2.0) -> float:
    values = ds["hdx"].values
    return float(values[np.argmin(np.abs(values - preferred))])


def _finest(da):
    """Value at the finest resolution where ``da`` (along ``resolution``) is finite."""
    v = da.values
    ok = np.flatnonzero(np.isfinite(v))
    return float(v[ok[-1]]) if ok.size else math.nan


def _kw(base: dict, **overrides) -> dict:
    """``base`` with ``overrides`` (selections that change one coordinate of a base)."""
    return {**base, **overrides}


PASS, FAIL = "PASS", "FAIL"


def _claim_rows(ds) -> list:
    """Rows ``(claim id, topic, quantity, measured, expected, verdict, detail)`` of the claims
    table; the id names the entry of ``sphverify.claims`` (statement, source, tolerance and its
    origin); every verdict is computed from the dataset (PASS: the claim holds here)."""
    K = "wendland-c2" if "wendland-c2" in ds["kernel"].values else str(ds["kernel"].values[0])
    hmax = float(ds["hdx"].max())
    h2 = _pick_hdx(ds, 2.0)
    rows = []
    ok = lambda cond: PASS if cond else FAIL  # noqa: E731
    box = dict(particle_set="box", layout="lattice", kernel=K, region="interior", norm="l2")

    def row(cid, topic, quantity, observed, expected, verdict, detail=""):
        rows.append((cid, topic, quantity, observed, expected, verdict, detail))

    # 1. interior O(h^2) until the dx/h floor (Quinlan et al. 2006)
    rep = {"grad-sym": "p-even", "grad-ham": "p-even", "grad-plain": "p-even", "grad-renorm": "p-even",
           "div": "u-even", "laplacian-eta0": "p-even", "morris-eta0": "u-even", "mg-eta0": "u-even"}
    for op, fname in rep.items():
        lo = _finest(ds["local_order"].sel(**box, operator=op, field=fname, hdx=hmax))
        o = float(ds["order"].sel(**box, operator=op, field=fname, hdx=hmax))
        row("cons.interior-order", "1", f"interior order of {op} ({fname}), box lattice, {K}, h/dx = {hmax:g}",
            f"{_f(lo)} (finest pair), {_f(o)} (all resolutions)", "2", ok(abs(lo - 2) < 0.3))
    if ds.sizes["kernel"] > 1:
        per = [(k, _finest(ds["local_order"].sel(**_kw(box, kernel=k, operator="grad-plain", field="p-even", hdx=hmax))))
               for k in ds["kernel"].values]
        row("cons.interior-order", "1", f"interior order of grad-plain, each kernel, h/dx = {hmax:g}",
            ", ".join(f"{k} {_f(v)}" for k, v in per), "2",
            ok(all(abs(v - 2) < 0.3 for _, v in per if np.isfinite(v))))
    fin = [(x, _finest(ds["error"].sel(**box, operator="grad-plain", field="p-even", hdx=x)),
            _finest(ds["local_order"].sel(**box, operator="grad-plain", field="p-even", hdx=x)))
           for x in ds["hdx"].values]
    row("cons.dx-h-floor", "1", "grad-plain error at the finest resolution (local order) per h/dx: the dx/h floor",
        "; ".join(f"h/dx {x:g}: {_f(e)} ({_f(lo, 2)})" for x, e, lo in fin),
        "saturates (order -> 0) at small h/dx, floor falls as h/dx rises", ok(fin[0][2] < 0.5 and fin[-1][2] > 1.5))
    ofh = float(ds["order_fixed_h"].sel(**box, operator="grad-plain", field="p-even"))
    ofh_p = float(ds["order_fixed_h"].sel(**_kw(box, layout="perturbed", operator="grad-plain", field="p-even"))) \
        if "perturbed" in ds["layout"].values else math.nan
    row("cons.fixed-h-slope", "1", f"fixed h = {ds.attrs['fixed_h']:g}: slope of grad-plain error against h/dx",
        f"lattice {_f(ofh)}, perturbed {_f(ofh_p)}", "< 0 (floor falls as h/dx rises)", ok(ofh < 0))
    if "slab" in ds["particle_set"].values:
        inner = dict(particle_set="slab", layout="lattice", kernel=K, region="interior", norm="linf",
                     field="p-even", hdx=h2)
        oh = float(ds["order"].sel(**inner, operator="grad-ham"))
        osy = float(ds["order"].sel(**inner, operator="grad-sym"))
        row("cons.slab-interior", "1",
            f"slab below the surface layer (deeper than one support, max), h/dx {h2:g}: order of grad-sym; grad-ham "
            "(summation density)", f"{_f(osy)}; {_f(oh)}", "2; < 1 (summation density fails at a free surface)",
            ok(abs(osy - 2) < 0.5 and oh < 1.0),
            "grad-ham's neighbours in the surface layer carry the underestimated summation density, so the "
            "error reaches two supports deep" if oh < 1.0 else "")
    delta = float(ds["eta_bias"].sel(kernel=K))
    predicted = delta * K_WAVE**2  # RMS of lap p = 2 k^2 * RMS(cos cos) = k^2
    # the h -> 0 floor c of e = a h^2 + c (the finest run at large h/dx still carries a h^2)
    lap_floor = float(ds["floor"].sel(**box, operator="laplacian", field="p-even", hdx=hmax))
    lap_fl_lo = float(ds["floor"].sel(**box, operator="laplacian", field="p-even", hdx=h2))
    lap_fin = _finest(ds["error"].sel(**box, operator="laplacian", field="p-even", hdx=hmax))
    row("cons.eta-floor", "1",
        f"Laplacian floor with eta^2 = 0.01 h^2 (laplacian, p-even, RMS): c of e = a h^2 + c at h/dx {hmax:g} and "
        f"{h2:g} (finest error at {hmax:g} shown)", f"{_f(lap_floor)} and {_f(lap_fl_lo)} (finest {_f(lap_fin)})",
        f"delta k^2 = {_f(predicted)} (delta = {_f(delta)}) at both",
        ok(abs(lap_floor - predicted) < 0.1 * predicted and abs(lap_fl_lo - predicted) < 0.1 * predicted))
    if "perturbed" in ds["layout"].values:
        pb = dict(box, layout="perturbed")
        osym = float(ds["order"].sel(**_kw(pb, operator="grad-sym", field="p-even", hdx=h2)))
        oi2 = float(ds["order"].sel(**_kw(pb, operator="I2", field="none", hdx=h2)))
        opl = float(ds["order"].sel(**_kw(pb, operator="grad-plain", field="p-even", hdx=h2)))
        oren = float(ds["order"].sel(**_kw(pb, operator="grad-renorm", field="p-even", hdx=h2)))
        row("cons.perturbed", "1",
            f"perturbed lattice (+-{ds.attrs['perturbation']:g} dx), h/dx {h2:g}: orders of grad-sym, I2, "
            "grad-plain, grad-renorm", f"{_f(osym)}, {_f(oi2)}, {_f(opl)}, {_f(oren)}",
            "-1, -1 (grow as 1/h); >= 0 (bounded); 2",
            ok(abs(osym + 1) < 0.3 and abs(oi2 + 1) < 0.3 and opl > -0.3 and abs(oren - 2) < 0.3))
        for eps in ds["eps"].values:
            oe = float(ds["order_eps"].sel(**_kw(pb, operator="grad-sym", field="p-even", eps=eps)))
            th = 2 * eps / (1 - eps) - 1
            row("cons.eps-path", "1", f"h ~ dx^(1-eps), eps = {eps:.3g}: order of grad-sym, perturbed lattice",
                _f(oe), f"{_f(th)} (= 2 eps/(1-eps) - 1 from eps (dx/h)^2/h)", ok(abs(oe - th) < 0.3))

    # 2. kernel moments
    i2_in = float(ds["error"].sel(**_kw(box, norm="linf", operator="I2", field="none")).max())
    row("cons.I2-interior", "2", "I2 inside, box lattice, max over all sweeps", _f(i2_in), "0", ok(i2_in < 1e-9))
    i4 = [(x, _finest(ds["error"].sel(**box, operator="I4", field="none", hdx=x))) for x in ds["hdx"].values]
    row("cons.I4-interior", "2", "I4 inside, box lattice (RMS, finest resolution) per h/dx",
        "; ".join(f"{x:g}: {_f(v)}" for x, v in i4), "0 (a dx/h floor, falls with h/dx)", ok(i4[-1][1] < 1e-3))
    for sname in ("slab", "disc"):
        if sname not in ds["particle_set"].values:
            continue
        srf = dict(particle_set=sname, layout="lattice", kernel=K, region="surface", norm="linf", hdx=h2)
        o2 = float(ds["order"].sel(**_kw(srf, operator="I2", field="none")))
        v2 = _finest(ds["error"].sel(**_kw(srf, operator="I2", field="none")))
        hh = _finest(ds["h"].sel(hdx=h2).where(np.isfinite(ds["error"].sel(**_kw(srf, operator="I2", field="none")))))
        row("cons.I2-surface", "2", f"I2 surface layer ({sname}, max), h/dx {h2:g}: order; h |I2| at the finest",
            f"{_f(o2)}; {_f(v2 * hh)}", "-1 (O(1/h))", ok(abs(o2 + 1) < 0.15))
        o4 = float(ds["order"].sel(**_kw(srf, operator="I4", field="none")))
        v4 = _finest(ds["error"].sel(**_kw(srf, operator="I4", field="none")))
        row("cons.I4-surface", "2", f"I4 surface layer ({sname}, max): order; value at the finest", f"{_f(o4)}; {_f(v4)}",
            "order 0, value O(1) (I4 is dimensionless)", ok(abs(o4) < 0.3 and v4 > 0.1))

    # 3. divergence
    for sname in ("slab", "disc"):
        if sname not in ds["particle_set"].values:
            continue
        srf = dict(particle_set=sname, layout="lattice", kernel=K, region="surface", norm="linf", hdx=h2)
        od = float(ds["order"].sel(**_kw(srf, operator="div", field="u-even")))
        vd = _finest(ds["error"].sel(**_kw(srf, operator="div", field="u-even")))
        row("cons.div-surface-pointwise", "3", f"<div u> pointwise, surface layer ({sname}, u-even, max): order; error",
            f"{_f(od)}; {_f(vd)}", "0 (inconsistent: O(1) error)", ok(abs(od) < 0.3))
        wo = ds["weak_div_order"].sel(particle_set=sname, layout="lattice", kernel=K)
        big = [float(wo.sel(hdx=x)) for x in ds["hdx"].values if x >= 2.0]
        row("cons.div-weak", "3", f"integrated error |sum V p <div u> - int p div u| ({sname}): order per h/dx",
            "; ".join(f"{x:g}: {_f(float(wo.sel(hdx=x)))}" for x in ds["hdx"].values), ">= 1 (O(h)) for h/dx >= 2",
            ok(all(v > 0.9 for v in big)))
    dev = float(np.nanmax(np.abs(ds["weak_div_sph"] - ds["weak_div_by_parts"])))
    row("cons.by-parts", "3", "sum V p <div u> + sum V u . <grad p>_sym (pairwise antisymmetry)", _f(dev),
        "0 (round-off)", ok(dev < 1e-10))

    # 4. interior limits of the viscous terms
    for op, tgt, cid in (("mg-eta0", "mu lap u + 2 mu grad div u", "cons.mg-interior-limit"),
                         ("morris-eta0", "mu lap u", "cons.morris-interior-limit")):
        lo = _finest(ds["local_order"].sel(**box, operator=op, field="u-even", hdx=hmax))
        row(cid, "4", f"{op.replace('-eta0', '')} (eta = 0) against {tgt}, u-even, h/dx {hmax:g}: order",
            _f(lo), "2", ok(abs(lo - 2) < 0.3))
    mvl = _finest(ds["error"].sel(**box, operator="mg-vs-lap", field="u-even", hdx=hmax))
    mg_e = _finest(ds["error"].sel(**box, operator="mg", field="u-even", hdx=hmax))
    row("cons.mg-not-laplacian", "4",
        "MG against mu lap u alone (u-even, div u != 0), RMS at the finest; MG against its limit",
        f"{_f(mvl)}; {_f(mg_e)}", f"O(1): 2 RMS(grad div u) = 2 k^2 = {_f(2 * K_WAVE**2)}", ok(mvl > 10 * mg_e))

    # 5. viscous operators in the surface layer (slab)
    if "slab" in ds["particle_set"].values:
        srf = dict(particle_set="slab", layout="lattice", kernel=K, region="surface", norm="linf", hdx=h2)
        orders = {f: (float(ds["order"].sel(**_kw(srf, operator="mg", field=f))),
                      float(ds["order"].sel(**_kw(srf, operator="morris", field=f))))
                  for f in ("u-odd", "u-potential", "u-even", "u-shear")}
        for fname in ("u-odd", "u-potential"):
            om, oo = orders[fname]
            row("cons.viscous-surface-normal", "5",
                f"surface layer (slab, max), {fname} (du/dn != 0): order of MG, Morris", f"{_f(om)}, {_f(oo)}",
                "-1, -1 (O(1/h))", ok(om < -0.85 and oo < -0.85))
        om, oo = orders["u-shear"]
        row("cons.viscous-surface-none", "5", "surface layer (slab, max), u-shear (grad u = 0 at the surface): "
            "order of MG, Morris", f"{_f(om)}, {_f(oo)}", "0, 0 (bounded)", ok(abs(om) < 0.3 and abs(oo) < 0.3))
        om, oo = orders["u-even"]
        row("cons.viscous-surface-tangential", "5",
            "surface layer (slab, max), u-even (du/dn = 0, du_x/dx != 0, div u != 0): order of MG, Morris",
            f"{_f(om)}, {_f(oo)}", "-1 (MG: strain r.D.r), 0 (Morris: du/dn)", ok(om < -0.85 and abs(oo) < 0.3))

    # 6. integrated viscous power
    if "integrated_dissipation_ratio" in ds:
        r = ds["integrated_dissipation_ratio"]
        res = r["resolution"].values
        hd = float(ds.attrs.get("dissipation_hdx", h2))
        for v, target, cid in (("mg", 1.0, "cons.mg-power"), ("morris", 0.5, "cons.morris-power")):
            fin = _finest(r.sel(viscosity=v))
            lim = float(ds["dissipation_ratio_limit"].sel(viscosity=v, particle_set="disc", layout="lattice",
                                                          kernel=K, field="u-strain", hdx=hd))
            lat = float(ds["dissipation_lattice_limit"].sel(viscosity=v, kernel=K, hdx=hd))
            row(cid, "6", f"disc, u = (x, -y): {v} power / int 2 mu D:D (finest res "
                f"{int(res[np.isfinite(r.sel(viscosity=v).values)][-1])}; extrapolated; lattice limit)",
                f"{_f(fin, 4)}; {_f(lim, 4)}; {_f(lat, 4)}", _f(target), ok(abs(lim - target) < 0.05 * target))
        th = _finest(ds["dissipation_ratio_theory"].sel(viscosity="morris", particle_set="disc", layout="lattice",
                                                        kernel=K, field="u-strain", hdx=hd))
        row("cons.morris-power", "6", "disc, u = (x, -y): Morris power / mu int |grad u|^2 (finest)", _f(th, 4), "1",
            ok(abs(th - 1) < 0.05))
        rot_mg = float(np.nanmax(np.abs(ds["viscous_power"].sel(viscosity="mg", particle_set="disc", field="u-rotation"))))
        rot_mo = _finest(ds["dissipation_ratio_theory"].sel(viscosity="morris", particle_set="disc", layout="lattice",
                                                            kernel=K, field="u-rotation", hdx=hd))
        row("cons.mg-rotation", "6", "disc, rigid rotation (-y, x): |MG power| (max)", _f(rot_mg), "0",
            ok(rot_mg < 1e-8))
        # the theory ratio's denominator is mu int |grad u|^2 = 2 mu pi R^2 for a rotation on the unit disc
        row("cons.morris-rotation", "6", "disc, rigid rotation (-y, x): Morris power / (mu int |grad u|^2 = "
            "2 mu pi R^2) (finest)", _f(rot_mo, 4), "1", ok(abs(rot_mo - 1) < 0.05))
    if "slab" in ds["particle_set"].values:
        sl = dict(particle_set="slab", layout="lattice", kernel=K, field="u-potential", hdx=h2)
        mg_s = float(ds["dissipation_ratio_limit"].sel(**_kw(sl, viscosity="mg")))
        mo_s = float(ds["dissipation_ratio_limit"].sel(**_kw(sl, viscosity="morris")))
        row("cons.slab-potential-power", "6",
            f"slab, potential wave mode: extrapolated power / int 2 mu D:D, MG and Morris (h/dx {h2:g})",
            f"{_f(mg_s, 4)}, {_f(mo_s, 4)}", "1, 0.5", ok(abs(mg_s - 1) < 0.05 and abs(mo_s - 0.5) < 0.025))
        ue = dict(sl, field="u-even")
        rt = _finest(ds["dissipation_ratio_theory"].sel(**_kw(ue, viscosity="mg")))
        r2 = float(ds["dissipation_ratio_limit"].sel(**_kw(ue, viscosity="mg")))
        row("cons.mg-power-divergent", "6",
            "slab, u-even (div u != 0): MG power / int (2 mu D:D + mu (div u)^2) (finest); / int 2 mu D:D (extrapolated, "
            "shown)", f"{_f(rt, 4)}; {_f(r2, 4)}", "1 (lambda = mu)", ok(abs(rt - 1) < 0.05))
    return rows


CLAIM_TOPICS = {"1": "interior O(h^2) until the dx/h floor", "2": "kernel moments", "3": "divergence",
                "4": "viscous limits inside", "5": "viscous terms at the surface", "6": "integrated viscous power"}


def claim_rows(ds) -> list[dict]:
    """The consistency claims as structured rows: ``id`` (entry of ``sphverify.claims``),
    ``claim`` (topic number), ``topic``, ``quantity``, ``observed``, ``expected``, ``verdict``
    (PASS / FAIL, computed from ``ds``), ``detail``, and ``statement`` / ``source`` from the
    registry entry."""
    from sphverify.claims import claim as registry_claim

    out = []
    for cid, topic, quantity, observed, expected, verdict, detail in _claim_rows(ds):
        entry = registry_claim(cid)
        out.append({"id": cid, "claim": topic, "topic": CLAIM_TOPICS.get(topic, ""), "quantity": quantity,
                    "observed": observed, "expected": expected, "verdict": verdict, "detail": detail,
                    "statement": entry.statement, "source": entry.source, "group": entry.group})
    return out


def claims_table(ds) -> str:
    """Markdown table of the lecture's claims with the measured numbers (see ``_claim_rows``)."""
    lines = [
        "| claim | quantity | measured | expected | verdict |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in claim_rows(ds):
        cells = (row["claim"], row["quantity"], row["observed"], row["expected"],
                 row["verdict"] + (f": {row['detail']}" if row["detail"] else ""))
        # a literal '|' (absolute values) would split the markdown cell
        lines.append("| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |")
    head = (f"Operator consistency study ({'quick' if ds.attrs.get('quick') else 'full'}): "
            f"{ds.attrs.get('n_configurations', '?')} configurations, "
            f"{ds.attrs.get('wall_time_s', float('nan')):.1f} s. Orders are slopes of log error "
            "against log h (O(1/h) is -1). Claims: 1 interior O(h^2) until the dx/h floor; 2 kernel "
            "moments; 3 divergence; 4 viscous limits inside; 5 viscous terms at the surface; "
            "6 integrated viscous power.")
    return head + "\n\n" + "\n".join(lines) + "\n"
