"""Template of the disabled-physics benchmark's control loop (``sphverify.bench.workprecision``).

The scheme-5 pair loop with nothing but what scheme 5 without viscosity, diffusion, walls and
body force needs: ``acc_i = sum_j c_ij grad_i W_ij`` and ``dq_i = sum_j e_ij u_ij . grad_i W_ij``
with the scheme's pair coefficients, written with the same neighbour loop and slot calls as
``solver.rhs_template.pair_forces`` (``solver.pairloop``) but without the viscous and diffusive
accumulators, the power outputs and the compile-time switches. Comparing it with the full loop
built with those terms off shows what a compiled-out term costs. The default binding is the
Wendland C2 derivative without its redundant ``q >= 2`` test; binding the guarded one separates
the kernel's own guard from that cost.
"""
# ruff: noqa: F841 -- a slot call ``name(...)`` uses the loop variables its bound function
# declares (assigned here, passed by the generated call)
import math  # noqa: F401 (the expanded kernel gradient calls math.sqrt)

from numba import njit, prange

from solver.neighbours import minimum_image  # noqa: F401 (the expanded neighbour loops call it)
from solver.pairloop import loop_parameters, pairs_with_gradient, pairs_within_support  # noqa: F401 (expanded)

# --- bindings (replaced by solver.specialise) ---
from solver.kernels import wendland_c2_dshape_over_q_within_support as kernel_dshape_over_q
from solver.physics import symmetric_momentum as momentum_coefficient
from solver.physics import volume_continuity as evolution_coefficient
# --- end bindings ---



@njit(cache=True, parallel=True)
def minimal_pair_forces(pos, vel, rho, vol, mass, p, nbr, count, lengths, par, n_fluid, acc, dq):
    """``acc_i = sum_j c_ij grad_i W_ij``, ``dq_i = sum_j e_ij u_ij . grad_i W_ij`` (scheme 5:
    ``c_ij = -(p_i + p_j) V_j / rho_i``, ``e_ij = rho_i V_j``), nothing else."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n_fluid):
        ui = vel[i, 0]
        vi = vel[i, 1]
        rho_i = rho[i]
        V_i = vol[i]
        m_i = mass[i]
        p_i = p[i]
        ax = 0.0
        ay = 0.0
        dq_i = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            V_j = vol[j]
            rho_j = rho[j]
            m_j = mass[j]
            p_j = p[j]
            c = momentum_coefficient(...)
            ax += c * gx
            ay += c * gy
            e = evolution_coefficient(...)
            dq_i += e * ((ui - vel[j, 0]) * gx + (vi - vel[j, 1]) * gy)
        acc[i, 0] = ax
        acc[i, 1] = ay
        dq[i] = dq_i
