"""Error budget of a study: which part of the error is the floor at each resolution.

A case that records, beside its total error ``E`` (``velocity_error_l1``), the distance of the
run from the continuum solution of its own model equations (``discretisation_error_l1``,
``D``) and that model solution's distance from the exact solution (``compressibility_error_l1``,
``C``: for a weakly-compressible run the O(Ma^2) part no resolution removes) gets this table.
``E <= D + C`` (the triangle inequality of the L1 norm; the three are normalised alike).
Where the study also has the same run at half the CFL number, the discretisation part splits
into

    time-step part  T = D(CFL) - D(CFL / 2)   (what halving the step changed)
    space part      S = D(CFL / 2)            (what is left at the smaller step)

and the floor is the largest of C, |T| and S; without that partner run it is the larger of C
and D. The values are the final ones (the run's last output time).
"""
from __future__ import annotations

import math

from .layout import Table

TOTAL, DISCRETISATION, MODEL = "velocity_error_l1", "discretisation_error_l1", "compressibility_error_l1"
#: configuration keys that do not change the computed solution (a half-CFL partner may differ in them)
_BOOKKEEPING = {"cfl", "threads", "snapshots", "n_outputs", "skin"}


def _final(run, name):
    v = run.scalars.get(f"final_{name}", math.nan)
    return float(v) if v is not None else math.nan


def _same_but_cfl(a, b) -> bool:
    keys = (set(a.config) | set(b.config)) - _BOOKKEEPING
    return all(a.config.get(k) == b.config.get(k) for k in keys)


def error_budget_rows(runs) -> list[dict]:
    """One row per ok run that records the three errors (module docstring), sorted by Mach
    number, CFL and resolution."""
    ok = [r for r in runs if r.status == "ok" and all(math.isfinite(_final(r, m)) for m in (TOTAL, DISCRETISATION, MODEL))]
    rows = []
    for r in ok:
        cfl = float(r.config.get("cfl", math.nan))
        half = [p for p in ok if p is not r and math.isclose(float(p.config.get("cfl", math.nan)), cfl / 2, rel_tol=1e-9)
                and _same_but_cfl(r, p)]
        total, disc, model = _final(r, TOTAL), _final(r, DISCRETISATION), _final(r, MODEL)
        others = ", ".join(f"{k}={v}" for k, v in sorted(r.point.items()) if k not in ("resolution", "mach", "cfl"))
        row = dict(resolution=r.config.get("resolution", math.nan), mach=r.config.get("mach", math.nan), cfl=cfl,
                   other=others, total=total, model=model, discretisation=disc, time=math.nan, space=math.nan)
        if half:
            row["space"] = _final(half[0], DISCRETISATION)
            row["time"] = disc - row["space"]
            parts = {"compressibility": model, "time step": abs(row["time"]), "space": row["space"]}
        else:
            parts = {"compressibility": model, "discretisation": disc}
        row["floor"] = max(parts, key=parts.get)
        row["floor_share"] = parts[row["floor"]] / sum(parts.values()) if sum(parts.values()) > 0 else math.nan
        rows.append(row)
    rows.sort(key=lambda d: (d["other"], d["mach"], -d["cfl"], d["resolution"]))
    return rows


def error_budget_table(study) -> Table | None:
    """The study's error budget (None when no run records the three errors)."""
    rows = error_budget_rows(study.runs)
    if not rows:
        return None
    t_end = next((r.config.get("t_end") for r in study.runs if r.config.get("t_end") is not None), None)
    with_other = any(d["other"] for d in rows)
    # the time-step / space split needs a run at half the CFL number; without any, its columns
    # would be all "-": they are left out and the note says why
    split = any(math.isfinite(d["time"]) for d in rows)
    cells = [([d["other"] or "-"] if with_other else [])
             + [d["resolution"], d["mach"], d["cfl"], d["total"], d["model"], d["discretisation"]]
             + ([d["time"] if math.isfinite(d["time"]) else "no half-CFL run",
                 d["space"] if math.isfinite(d["space"]) else "no half-CFL run"] if split else [])
             + [f"{d['floor']} ({100 * d['floor_share']:.0f} %)"] for d in rows]
    columns = (["resolution", "Ma", "CFL", "total E", "compressibility C", "discretisation D"]
               + (["time step T", "space S"] if split else []) + ["floor (share of the parts)"])
    note = ("E: velocity error against the exact (incompressible) solution; C: the weakly-compressible "
            "flow at the run's Mach number against it (spectral reference, the O(Ma^2) part no "
            "resolution removes); D: the run against that flow (E <= D + C). ")
    note += ("With a run at half the CFL number: T = D(CFL) - D(CFL/2), S = D(CFL/2). The floor is the largest part."
             if split else "No run of this study has a partner at half the CFL number, so D is not split into "
             "its time-step and space parts. The floor is the larger of C and D.")
    return Table((["other swept values"] if with_other else []) + columns, cells,
                 title="Error budget" + (f" at t = {t_end:g}" if t_end is not None else ""), note=note)
