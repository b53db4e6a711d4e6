"""Template of the compiled right-hand side: pair loops over a neighbour list.

This file is valid Python and documents the loops, but it is not called directly:
``solver.specialise`` copies it into a generated module whose binding block names the chosen
kernel, scheme, viscous term, EOS and diffusion, and sets the ``HAS_*`` constants, and expands
its loops (``solver.pairloop``: the one neighbour loop, the slot calls from the bound functions'
declared parameters, ``pair_forces_corrected`` as the body of ``pair_forces``). Numba
treats module globals as compile-time constants, so a term that is off is removed when the
loop is compiled (no viscous work without viscosity, no diffusion work without diffusion).
Verified by comparing ``inspect_asm()`` of the inviscid and MG builds (the inviscid loop has
no division by ``r^2 + eta^2``) and by the benchmark ``make bench`` (cost ratio per pair).

Arrays cover fluid then ghost particles; rows ``i < n_fluid`` are computed. ``par`` carries
the runtime scalars (indices ``P_*`` below) so one build serves every h, c0 and mu.
"""
# ruff: noqa: F821, F841 -- a slot call ``name(...)`` uses the loop variables its bound function
# declares (assigned here, passed by the generated call), and the shared loop body names the
# arrays of every entry point under compile-time constants that are false where they are absent
import math

from numba import njit, prange

from solver.neighbours import minimum_image  # noqa: F401 (the expanded neighbour loops call it)

# --- bindings (replaced by solver.specialise) ---
from solver.kernels import wendland_c2_shape as kernel_shape
from solver.kernels import wendland_c2_dshape_over_q as kernel_dshape_over_q
from solver.physics import symmetric_momentum as momentum_coefficient
from solver.physics import volume_continuity as evolution_coefficient
from solver.physics import monaghan_gingold_pair as viscous_pair
from solver.eos import linear_pressure as pressure_of
HAS_EVOLUTION = True
HAS_VISCOSITY = True
HAS_DIFFUSION = False
DIFFUSION_RENORMALISED = False
DIFFUSION_LAGGED = False
HAS_KERNEL_CORRECTION = False
HAS_LAPLACIAN_CORRECTION = False
# --- end bindings ---
# (a binding left out of a request keeps the default above; the slot calls ``name(...)`` pass
# the bound function's declared parameters, solver.registry.SLOTS)

# LLVM flags of the pair loops: "arcp" lets a division by a loop-invariant (1/rho_i) or by a
# shared denominator (r^2 + eta^2 of MG and of the diffusion term) become one reciprocal and
# products, "contract" fuses multiply-adds. No reassociation and no finite-math assumption: the
# sums keep their order (thread counts give equal bits) and NaN checks keep working. Measured
# (Taylor-Green res 80, scheme 5 + MG, one thread): 14.2 -> 11.5 ns per pair; results change
# at round-off (the operator-equivalence tests compare to 1e-12).
PAIR_LOOP_FASTMATH = {"arcp", "contract"}

# the runtime parameter vector ``par`` (one layout for every compiled loop)
from solver.params import (N_PAR, P_BACKGROUND, P_C0, P_DIFF_COEF, P_ETA2, P_H_INV, P_MU,  # noqa: F401
                           P_NORM_GRAD, P_NORM_W, P_RHO0, P_SUPPORT2, P_VISC_DIM_FACTOR)
# the pair physics shared with the consistency operators (solver.operators_template)
from solver.physics import (antuono_correction_pair, molteni_colagrossi_pair, renormalisation_pair,
                            renormalised_solve)
# the corrected scheme's extra pair physics (docs/corrected_scheme.md)
from solver.physics import correction_matrix, corrected_difference, laplacian_moment_pair
# the neighbour loop and the shared loop body, expanded by solver.specialise (solver.pairloop)
from solver.pairloop import body_of, loop_parameters, pairs_with_gradient, pairs_within_support  # noqa: F401


@njit(cache=True, parallel=True, fastmath=PAIR_LOOP_FASTMATH)
def pair_forces(pos, vel, rho, vol, mass, p, grad_rho, nbr, count, lengths, par, n_fluid,
                acc, dq, visc_power, diff_power, grad_rho_next):
    """Momentum, density/volume evolution, viscous and diffusive terms of particle i: the pair
    loop of every scheme (``pair_forces_corrected`` is this loop with the corrected scheme's
    arrays).

    ``acc_i = sum_j c_ij grad_i W_ij + (mu V_i/m_i) sum_j visc_ij V_j``,
    ``dq_i = sum_j e_ij u_ij . grad_i W_ij + delta h c0 sum_j psi_ij . grad_i W_ij V_j``,
    with ``c_ij``, ``e_ij`` from the scheme (docs/schemes.md), ``visc_ij`` the bound viscous
    pair term, ``psi_ij`` Molteni-Colagrossi or Antuono. Per particle it also stores the viscous
    power ``-m_i u_i . visc_i`` and the diffusive power ``-m_i p_i/rho_i^2 D_i``. With the
    lagged Antuono gradient it also accumulates this state's renormalised density gradient
    into ``grad_rho_next`` (the next evaluation's ``grad_rho``; as ``renormalised_gradient``).
    The corrected scheme (docs/corrected_scheme.md) takes the momentum and evolution terms on
    the corrected kernel gradient ``L_i grad_i W_ij`` (``HAS_KERNEL_CORRECTION``, ``L_i`` in
    ``corr``) and the viscous pair on the corrected difference ``u_ij - G_i r_ij`` scaled by
    ``lap_norm_i`` (``HAS_LAPLACIAN_CORRECTION``, ``G_i`` in ``grad_u``).
    """
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n_fluid):
        ui = vel[i, 0]
        vi = vel[i, 1]
        rho_i = rho[i]
        V_i = vol[i]
        m_i = mass[i]
        p_i = p[i]
        if HAS_KERNEL_CORRECTION:
            l00 = corr[i, 0, 0]
            l01 = corr[i, 0, 1]
            l10 = corr[i, 1, 0]
            l11 = corr[i, 1, 1]
        if HAS_LAPLACIAN_CORRECTION:
            g00 = grad_u[i, 0, 0]
            g01 = grad_u[i, 0, 1]
            g10 = grad_u[i, 1, 0]
            g11 = grad_u[i, 1, 1]
        ax = 0.0
        ay = 0.0
        fx = 0.0
        fy = 0.0
        dq_i = 0.0
        d_i = 0.0
        b00 = 0.0
        b01 = 0.0
        b10 = 0.0
        b11 = 0.0
        g0 = 0.0
        g1 = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            if HAS_KERNEL_CORRECTION:
                cx = l00 * gx + l01 * gy
                cy = l10 * gx + l11 * gy
            else:
                cx = gx
                cy = gy
            V_j = vol[j]
            rho_j = rho[j]
            m_j = mass[j]
            p_j = p[j]
            if DIFFUSION_LAGGED:
                e00, e01, e10, e11, f0, f1 = renormalisation_pair(gx * V_j, gy * V_j, dx, dy, rho_j - rho_i)
                b00 += e00
                b01 += e01
                b10 += e10
                b11 += e11
                g0 += f0
                g1 += f1
            c = momentum_coefficient(...)
            ax += c * cx
            ay += c * cy
            if HAS_EVOLUTION or HAS_VISCOSITY:
                dux = ui - vel[j, 0]
                duy = vi - vel[j, 1]
                if HAS_EVOLUTION:
                    e = evolution_coefficient(...)
                    dq_i += e * (dux * cx + duy * cy)
                if HAS_VISCOSITY:
                    if HAS_LAPLACIAN_CORRECTION:
                        dux, duy = corrected_difference(dux, duy, dx, dy, g00, g01, g10, g11)
                    vx, vy = viscous_pair(...)
                    fx += vx * V_j
                    fy += vy * V_j
            if HAS_DIFFUSION:
                s = molteni_colagrossi_pair(rho_i, rho_j, dx, dy, r2, gx, gy, eta2)
                if DIFFUSION_RENORMALISED:
                    s += antuono_correction_pair(grad_rho[i, 0], grad_rho[i, 1], grad_rho[j, 0], grad_rho[j, 1],
                                                 gx, gy)
                d_i += s * V_j
        if HAS_VISCOSITY:
            # mu V_i / m_i is mu / rho_i for every scheme but 4bis, whose Shepard density is
            # not m/V: this form keeps the pair force symmetric, hence momentum, there too
            visc_scale = mu * V_i / m_i
            if HAS_LAPLACIAN_CORRECTION:
                visc_scale *= lap_norm[i]
            fx *= visc_scale
            fy *= visc_scale
            ax += fx
            ay += fy
            visc_power[i] = -m_i * (ui * fx + vi * fy)
        acc[i, 0] = ax
        acc[i, 1] = ay
        if HAS_EVOLUTION:
            if HAS_DIFFUSION:
                d_i *= diff_coef
                dq_i += d_i
                diff_power[i] = -m_i * p_i / (rho_i * rho_i) * d_i
            dq[i] = dq_i
        if DIFFUSION_LAGGED:
            grad_rho_next[i, 0], grad_rho_next[i, 1] = renormalised_solve(b00, b01, b10, b11, g0, g1)


@njit(cache=True, parallel=True)
def pair_forces_corrected(pos, vel, rho, vol, mass, p, grad_rho, corr, grad_u, lap_norm, nbr, count, lengths,
                          par, n_fluid, acc, dq, visc_power, diff_power):
    """``pair_forces`` for the corrected scheme (docs/corrected_scheme.md), with its arrays
    ``corr = L_i``, ``grad_u = G_i``, ``lap_norm = 2 / tr N_i`` from ``correction_terms``;
    compiled without the pair loop's fast-math flags, as the corrected scheme always was (no
    lagged gradient: refused with it)."""
    body_of(pair_forces)


@njit(cache=True, parallel=True)
def correction_terms(pos, vel, vol, nbr, count, lengths, par, n_fluid, corr, grad_u, lap_norm):
    """The corrected scheme's per-particle pre-pass (docs/corrected_scheme.md), one pass over
    the neighbours: ``corr_i = L_i = B_i^-1`` (``correction_matrix``), the corrected velocity
    gradient ``grad_u_i[a, b] = sum_j (u_j - u_i)_a (L_i grad_i W_ij)_b V_j`` (exact for linear
    velocity fields) and ``lap_norm_i = 2 / tr N_i`` (``laplacian_moment_pair``)."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n_fluid):
        b00 = 0.0
        b01 = 0.0
        b10 = 0.0
        b11 = 0.0
        r00 = 0.0
        r01 = 0.0
        r10 = 0.0
        r11 = 0.0
        tr = 0.0
        for j, dx, dy, r2 in pairs_within_support(i, pos, nbr, count, lengths, support2):
            F = norm_grad * kernel_dshape_over_q(math.sqrt(r2) * h_inv)
            V_j = vol[j]
            gx = F * dx * V_j
            gy = F * dy * V_j
            e00, e01, e10, e11, _, _ = renormalisation_pair(gx, gy, dx, dy, 0.0)
            b00 += e00
            b01 += e01
            b10 += e10
            b11 += e11
            du0 = vel[j, 0] - vel[i, 0]
            du1 = vel[j, 1] - vel[i, 1]
            r00 += du0 * gx
            r01 += du0 * gy
            r10 += du1 * gx
            r11 += du1 * gy
            tr += laplacian_moment_pair(dx, dy, r2, F * dx, F * dy, eta2) * V_j
        l00, l01, l10, l11 = correction_matrix(b00, b01, b10, b11)
        corr[i, 0, 0] = l00
        corr[i, 0, 1] = l01
        corr[i, 1, 0] = l10
        corr[i, 1, 1] = l11
        # G = G_raw L^T
        grad_u[i, 0, 0] = r00 * l00 + r01 * l01
        grad_u[i, 0, 1] = r00 * l10 + r01 * l11
        grad_u[i, 1, 0] = r10 * l00 + r11 * l01
        grad_u[i, 1, 1] = r10 * l10 + r11 * l11
        lap_norm[i] = 2.0 / tr if tr > 0.0 else 1.0


@njit(cache=True, parallel=True, fastmath=PAIR_LOOP_FASTMATH)
def kernel_sums(pos, weight, nbr, count, lengths, par, n_fluid, out):
    """``out_i = weight_i W(0) + sum_j weight_j W_ij``: the density summation (weight = m,
    scheme 1), the inverse volume (weight = 1, scheme 3) or the Shepard denominator (weight = V)."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    w0 = norm_w * kernel_shape(0.0)
    for i in prange(n_fluid):
        s = weight[i] * w0
        for j, dx, dy, r2 in pairs_within_support(i, pos, nbr, count, lengths, support2):
            s += weight[j] * norm_w * kernel_shape(math.sqrt(r2) * h_inv)
        out[i] = s


@njit(cache=True, parallel=True, fastmath=PAIR_LOOP_FASTMATH)
def renormalised_gradient(pos, field, vol, nbr, count, lengths, par, n_fluid, out):
    """``<grad f>^L_i = L_i sum_j (f_j - f_i) grad_i W_ij V_j``,
    ``L_i = [sum_j grad_i W_ij (x) (r_j - r_i) V_j]^-1`` (Antuono et al. 2010), exact for
    linear fields on any particle set. Where the matrix is singular (isolated particles) the
    plain gradient is returned."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n_fluid):
        b00 = 0.0
        b01 = 0.0
        b10 = 0.0
        b11 = 0.0
        g0 = 0.0
        g1 = 0.0
        for j, dx, dy, r2 in pairs_within_support(i, pos, nbr, count, lengths, support2):
            F = norm_grad * kernel_dshape_over_q(math.sqrt(r2) * h_inv) * vol[j]
            e00, e01, e10, e11, f0, f1 = renormalisation_pair(F * dx, F * dy, dx, dy, field[j] - field[i])
            b00 += e00
            b01 += e01
            b10 += e10
            b11 += e11
            g0 += f0
            g1 += f1
        out[i, 0], out[i, 1] = renormalised_solve(b00, b01, b10, b11, g0, g1)


@njit(cache=True)
def pressures(rho, rho0, c0, p_background, n, out):
    """Pressure from the bound EOS (serial: a parallel region costs more than this loop)."""
    for i in range(n):
        out[i] = pressure_of(rho[i], rho0, c0, p_background)


@njit(cache=True, parallel=True, fastmath=PAIR_LOOP_FASTMATH)
def surface_and_shifting_terms(pos, vol, nbr, count, lengths, par, n_fluid, w_dx, shift_r, shift_n,
                               div_r, moment, shift):
    """Per fluid particle, in one pass over the neighbours:
    ``div_r_i = sum_j (r_j - r_i) . grad_i W_ij V_j`` (= d inside; the free-surface criterion of
    Lee et al. 2008 flags ``div_r < 1.5`` in 2D), ``moment_i = sum_j grad_i W_ij V_j`` (the I2
    moment; ``-moment`` points out of the fluid at a surface), and the delta+-SPH shifting sum
    ``shift_i = sum_j [1 + R (W_ij / W(dx))^n] grad_i W_ij V_j`` (Sun et al. 2017)."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n_fluid):
        d = 0.0
        m0 = 0.0
        m1 = 0.0
        s0 = 0.0
        s1 = 0.0
        for j, dx, dy, r2 in pairs_within_support(i, pos, nbr, count, lengths, support2):
            q = math.sqrt(r2) * h_inv
            F = norm_grad * kernel_dshape_over_q(q) * vol[j]
            gx = F * dx
            gy = F * dy
            d -= dx * gx + dy * gy
            m0 += gx
            m1 += gy
            ratio = norm_w * kernel_shape(q) / w_dx
            if shift_n == 4.0:  # the usual exponent: two products instead of pow()
                ratio2 = ratio * ratio
                c = 1.0 + shift_r * ratio2 * ratio2
            else:
                c = 1.0 + shift_r * ratio ** shift_n
            s0 += c * gx
            s1 += c * gy
        div_r[i] = d
        moment[i, 0] = m0
        moment[i, 1] = m1
        shift[i, 0] = s0
        shift[i, 1] = s1
