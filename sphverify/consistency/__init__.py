"""Operator consistency study: SPH operators on static particle sets against analytic
fields, inside the fluid and in the free-surface layer, as h -> 0 and as h/dx grows.

What is evaluated (docs/schemes.md, "Operators the consistency study applies"; docs/cases.md,
"Operator consistency"), with ``r_ij = r_i - r_j``, ``V_j = m_j / rho_j = dx^2``, ``rho0 = 1``,
``mu = 1``:

- gradients of a scalar p: symmetric ``sum_j (p_j + p_i) grad_i W_ij V_j`` (scheme 5),
  Hamiltonian ``rho_i sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) grad_i W_ij`` with the summation
  density of scheme 1 (with a uniform density it would equal the symmetric form identically),
  plain ``sum_j (p_j - p_i) grad_i W_ij V_j`` and renormalised ``L_i`` times the plain one;
- the Laplacian, Morris' form applied to p;
- ``<div u>_i = sum_j (u_j - u_i) . grad_i W_ij V_j``;
- the Monaghan-Gingold and Morris viscous sums, ``eta^2 = 0.01 h^2``;
- the kernel moments ``I2 = sum_j grad_i W_ij V_j`` and ``I4 = Id - sum_j r_ji (x) grad_i W_ij V_j``.

Particle sets: the periodic unit box (no surface), a slab ``0 <= x < 1`` (periodic) by
``-D <= y <= 0`` with free surfaces at ``y = 0`` and ``y = -D`` (the bottom layer is excluded
from the pointwise statistics), and the unit disc (a lattice clipped to ``r < 1``); each as a
lattice or a seeded perturbed lattice. Particles within one kernel support of the surface are
the "surface" region, the others "interior".

Errors are absolute (fields have unit amplitude and wavenumber ``k = 2 pi``: ``|grad p| ~ k``,
``|lap p| ~ 2 k^2``), per particle the Euclidean norm of the error vector (Frobenius for I4),
then reduced over a region as an RMS (``l2``) or a maximum (``linf``).

Three sweeps (Quinlan et al. 2006): resolution up at fixed h/dx, h/dx up at fixed h, and
``h ~ dx^(1 - eps)``. Fitted orders are least-squares slopes of log error against log h (or
log h/dx). ``claims_table`` turns the dataset into the markdown table of the lecture's claims
with the measured numbers.

The viscous and Laplacian operators are also evaluated with ``eta = 0`` in the box (operators
``*-eta0``): with ``eta^2 = 0.01 h^2`` they tend to ``(1 - delta)`` times their targets
(``eta_bias``, 1-2 % depending on the kernel), a floor that no h or h/dx removes, and the
``eta = 0`` rows separate it from the dx/h floor.

Dataset (``run_consistency_study``): ``error(particle_set, layout, kernel, operator, field,
region, norm, hdx, resolution)`` with ``h = hdx / resolution``; ``error_fixed_h`` and
``error_eps`` for the other two sweeps; fitted ``order``, ``local_order``, ``floor``,
``order_fixed_h``, ``order_eps``; the weak-divergence integrals and ``weak_div_order``; the
viscous power and ``dissipation_ratio`` (to ``int 2 mu D:D``), ``dissipation_ratio_theory`` (to
what each term should dissipate), their h -> 0 extrapolation and the infinite-lattice limit;
``integrated_dissipation_ratio(viscosity, resolution)`` for the disc with ``u = (x, -y)``.
"""
from __future__ import annotations

from pathlib import Path

from .study import run_consistency_study
from .claims import claims_table

# the package's parts, re-exported so that ``sphverify.consistency.X`` keeps working
from .sets import *  # noqa: E402,F401,F403
from .operators import *  # noqa: E402,F401,F403
from .study import *  # noqa: E402,F401,F403
from .claims import *  # noqa: E402,F401,F403
from .claims import _claim_rows  # noqa: E402,F401


CLI_NAME = "consistency"


def write_study(ds, path):
    """Write the dataset to netCDF atomically (temporary file in the same folder, then
    ``os.replace``): an interrupted run leaves the old file or none."""
    from sphverify.io import write_dataset
    from sphverify.provenance import provenance

    for key, value in provenance().items():  # version, commit, libraries, host, time
        ds.attrs.setdefault(key, value)
    return write_dataset(ds, path)


def add_cli(subparsers):
    """Register ``sphverify consistency`` on an ``argparse`` subparsers object; the handler is
    stored as the parser default ``handler`` (call ``args.handler(args)``)."""
    p = subparsers.add_parser(
        CLI_NAME, help="operator consistency study (static particle sets, analytic fields)",
        description="Apply the SPH operators to analytic fields on static particle sets (periodic box, "
                    "free-surface slab, disc), sweep h and h/dx, write one netCDF dataset and a "
                    "markdown table of the lecture's claims.")
    p.add_argument("--out", required=True, help="output netCDF file (written atomically)")
    p.add_argument("--quick", action="store_true", help="reduced study (one kernel, fewer resolutions)")
    p.add_argument("--table", default=None, metavar="FILE.md",
                   help="also write the claims table (markdown) here; default: next to --out")
    p.add_argument("--quiet", action="store_true", help="no per-configuration log on stderr")
    p.set_defaults(handler=run_cli)
    return p


def run_cli(args) -> int:
    """Handler of ``sphverify consistency``: run, write the dataset and the claims table."""
    import sys

    progress = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    ds = run_consistency_study(quick=args.quick, progress=progress)
    out = Path(args.out)
    table = claims_table(ds)
    ds.attrs["claims_table"] = table
    write_study(ds, out)
    table_path = Path(args.table) if args.table else out.with_suffix(".md")
    from sphverify.io import atomic_write

    atomic_write(table_path, table, record=True)  # the sidecar that marks it as sphverify's
    print(table)
    print(f"wrote {out} and {table_path} ({ds.attrs['wall_time_s']:.1f} s)", file=sys.stderr)
    return 0


def cli_main(argv) -> int:
    """``sphverify consistency ARGS`` for a dispatcher that passes the remaining argv."""
    import argparse

    parser = argparse.ArgumentParser(prog="sphverify", allow_abbrev=False)
    sub = parser.add_subparsers(dest="command")
    add_cli(sub)
    args = parser.parse_args([CLI_NAME] + list(argv))
    return args.handler(args)
