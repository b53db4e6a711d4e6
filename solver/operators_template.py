"""Template of the compiled SPH operators applied to static particle sets (consistency study).

Like ``solver.rhs_template`` this file is valid Python but is used through
``solver.specialise``: the binding block names the kernel, so each kernel gets one small
generated module that Numba caches on disk (a closure over the kernel would miss the cache on
every process start). One module per kernel holds all the loops below; ``viscous_operator``
also takes a viscous pair term (one module per kernel and viscosity). Every loop runs over
the neighbours with the one neighbour loop of ``solver.pairloop``.

One source of pair physics: every pair term here is the ``@njit`` function of
``solver.physics`` that the right-hand side (``solver.rhs_template``) calls, and the runtime
vector ``par`` has the layout of ``solver.params``. The operators are the solver's own sums,
evaluated on a given field instead of the run's state; ``tests/test_operator_equivalence.py``
asserts that they equal the right-hand side's terms to round-off, term by term.

Conventions (docs/schemes.md): ``r_ij = r_i - r_j``, ``grad_i W_ij = sigma/h^(d+2) (f'(q)/q)
r_ij``, ``V_j = m_j / rho_j``. Array layouts put the particle index first (``f[i, field]``,
``out[i, field, axis]``) so that the accumulators of particle i are contiguous. Rows
``i < n`` are computed; neighbours may be any particle of the neighbour list.
"""
# ruff: noqa: F841 -- the slot call ``viscous_pair(...)`` uses the loop variables its bound
# function declares (assigned here, passed by the generated call)
import math

from numba import njit, prange

from solver.neighbours import minimum_image  # noqa: F401 (the expanded neighbour loops call it)
from solver.pairloop import loop_parameters, pairs_with_gradient, pairs_within_support  # noqa: F401 (expanded)

# --- bindings (replaced by solver.specialise) ---
from solver.kernels import wendland_c2_shape as kernel_shape
from solver.kernels import wendland_c2_dshape_over_q as kernel_dshape_over_q
from solver.physics import monaghan_gingold_pair as viscous_pair
# --- end bindings ---

from solver.physics import (
    antuono_correction_pair,
    corrected_difference,
    correction_matrix,
    difference_momentum,
    laplacian_moment_pair,
    hamiltonian_momentum,
    mass_continuity,
    molteni_colagrossi_pair,
    monaghan_gingold_pair,
    morris_pair,
    renormalised_solve,
    symmetric_momentum,
    volume_continuity,
    volume_evolution,
    volume_momentum,
)


@njit(cache=True, parallel=True)
def kernel_moments(pos, vol, mass, nbr, count, lengths, par, n, rho, i2, b):
    """Per particle: the summation density ``rho_i = m_i W(0) + sum_j m_j W_ij`` (scheme 1),
    the zeroth gradient moment ``I2_i = sum_j grad_i W_ij V_j`` and the first gradient moment
    ``B_i[a, c] = sum_j (grad_i W_ij)_a (r_j - r_i)_c V_j``.

    ``B_i`` is the matrix whose inverse is Antuono's ``L_i`` (docs/schemes.md, delta-SPH) and
    ``I4_i = Id - B_i^T`` (since ``(r_ji (x) grad_i W_ij)[a, c] = B_i[c, a]``).
    """
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    w0 = norm_w * kernel_shape(0.0)
    for i in prange(n):
        s = mass[i] * w0
        gx_sum = 0.0
        gy_sum = 0.0
        b00 = 0.0
        b01 = 0.0
        b10 = 0.0
        b11 = 0.0
        for j, dx, dy, r2 in pairs_within_support(i, pos, nbr, count, lengths, support2):
            q = math.sqrt(r2) * h_inv
            s += mass[j] * norm_w * kernel_shape(q)
            F = norm_grad * kernel_dshape_over_q(q) * vol[j]
            gx = F * dx
            gy = F * dy
            gx_sum += gx
            gy_sum += gy
            # r_j - r_i = -(dx, dy)
            b00 -= gx * dx
            b01 -= gx * dy
            b10 -= gy * dx
            b11 -= gy * dy
        rho[i] = s
        i2[i, 0] = gx_sum
        i2[i, 1] = gy_sum
        b[i, 0, 0] = b00
        b[i, 0, 1] = b01
        b[i, 1, 0] = b10
        b[i, 1, 1] = b11


@njit(cache=True, parallel=True)
def scalar_operators(pos, vol, mass, rho, b, f, nbr, count, lengths, par, n,
                     grad_sym, grad_ham, grad_vol, grad_plain, grad_renorm, lap):
    """Gradients and Laplacian of the scalar fields ``f[:, s]`` at every particle, each built
    from the solver's momentum pair coefficient ``c_ij`` (``du_i/dt = sum_j c_ij grad_i W_ij``
    for a pressure field ``f``), so that the estimate of ``grad f`` is ``-rho_i`` times the
    scheme's acceleration:

    - symmetric (scheme 5, ``symmetric_momentum``): ``sum_j (f_j + f_i) grad_i W_ij V_j``;
    - Hamiltonian (schemes 1, 2, ``hamiltonian_momentum``):
      ``rho_i sum_j m_j (f_i/rho_i^2 + f_j/rho_j^2) grad_i W_ij``;
    - volume (schemes 3, 4, 4bis, ``volume_momentum``, ``rho_i = m_i / V_i``):
      ``(1/V_i) sum_j (f_i V_i^2 + f_j V_j^2) grad_i W_ij``;
    - plain (zeroth-order consistent): ``sum_j (f_j - f_i) grad_i W_ij V_j``, and renormalised
      ``L_i`` times it (``renormalised_solve`` with ``B_i`` from ``kernel_moments``: the
      gradient of Antuono's diffusion term);
    - Laplacian: the Morris pair (``morris_pair``) applied to a scalar,
      ``2 sum_j [r_ij . grad_i W_ij / (r^2 + eta^2)] (f_i - f_j) V_j``.
    """
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    nf = f.shape[1]
    for i in prange(n):
        rho_i = rho[i]
        V_i = vol[i]
        m_i = mass[i]
        for s in range(nf):
            grad_sym[i, s, 0] = 0.0
            grad_sym[i, s, 1] = 0.0
            grad_ham[i, s, 0] = 0.0
            grad_ham[i, s, 1] = 0.0
            grad_vol[i, s, 0] = 0.0
            grad_vol[i, s, 1] = 0.0
            grad_plain[i, s, 0] = 0.0
            grad_plain[i, s, 1] = 0.0
            lap[i, s] = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            V_j = vol[j]
            m_j = mass[j]
            rho_j = rho[j]
            for s in range(nf):
                fi = f[i, s]
                fj = f[j, s]
                c_sym = symmetric_momentum(fi, fj, rho_i, rho_j, V_i, V_j, m_i, m_j)
                c_ham = hamiltonian_momentum(fi, fj, rho_i, rho_j, V_i, V_j, m_i, m_j)
                c_vol = volume_momentum(fi, fj, rho_i, rho_j, V_i, V_j, m_i, m_j)
                c_plain = (fj - fi) * V_j
                grad_sym[i, s, 0] += c_sym * gx
                grad_sym[i, s, 1] += c_sym * gy
                grad_ham[i, s, 0] += c_ham * gx
                grad_ham[i, s, 1] += c_ham * gy
                grad_vol[i, s, 0] += c_vol * gx
                grad_vol[i, s, 1] += c_vol * gy
                grad_plain[i, s, 0] += c_plain * gx
                grad_plain[i, s, 1] += c_plain * gy
                lx, _ = morris_pair(fi - fj, 0.0, dx, dy, r2, gx, gy, eta2, dim_factor)
                lap[i, s] += lx * V_j
        for s in range(nf):
            grad_sym[i, s, 0] *= -rho_i
            grad_sym[i, s, 1] *= -rho_i
            grad_ham[i, s, 0] *= -rho_i
            grad_ham[i, s, 1] *= -rho_i
            grad_vol[i, s, 0] *= -m_i / V_i
            grad_vol[i, s, 1] *= -m_i / V_i
            grad_renorm[i, s, 0], grad_renorm[i, s, 1] = renormalised_solve(
                b[i, 0, 0], b[i, 0, 1], b[i, 1, 0], b[i, 1, 1], grad_plain[i, s, 0], grad_plain[i, s, 1])


@njit(cache=True, parallel=True)
def vector_operators(pos, vol, mass, rho, u, nbr, count, lengths, par, n,
                     div, drho_mass, dvol, mg, morris):
    """Divergence, the evolution sums of the schemes and the two viscous sums of the vector
    fields ``u[:, v, :]`` (``u_ij = u_i - u_j``), each from the solver's pair function:

    - ``<div u>_i = sum_j (u_j - u_i) . grad_i W_ij V_j``, that is ``-1/rho_i`` times scheme 5's
      ``drho_i/dt = sum_j rho_i V_j u_ij . grad_i W_ij`` (``volume_continuity``);
    - ``drho_mass``: scheme 2's ``drho_i/dt = sum_j m_j u_ij . grad_i W_ij`` (``mass_continuity``);
    - ``dvol``: schemes 4, 4bis, ``dV_i/dt = -V_i^2 sum_j u_ij . grad_i W_ij`` (``volume_evolution``);
    - Monaghan-Gingold (``monaghan_gingold_pair``):
      ``2 (d+2) sum_j [u_ij . r_ij / (r^2 + eta^2)] grad_i W_ij V_j``;
    - Morris (``morris_pair``): ``2 sum_j [r_ij . grad_i W_ij / (r^2 + eta^2)] u_ij V_j``.
    The viscous accelerations are ``mu V_i / m_i`` (= ``mu / rho_i``) times these sums, as in
    the right-hand side.
    """
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    nv = u.shape[1]
    for i in prange(n):
        rho_i = rho[i]
        V_i = vol[i]
        m_i = mass[i]
        for v in range(nv):
            div[i, v] = 0.0
            drho_mass[i, v] = 0.0
            dvol[i, v] = 0.0
            mg[i, v, 0] = 0.0
            mg[i, v, 1] = 0.0
            morris[i, v, 0] = 0.0
            morris[i, v, 1] = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            V_j = vol[j]
            m_j = mass[j]
            rho_j = rho[j]
            e_vol = volume_continuity(0.0, 0.0, rho_i, rho_j, V_i, V_j, m_i, m_j)
            e_mass = mass_continuity(0.0, 0.0, rho_i, rho_j, V_i, V_j, m_i, m_j)
            e_evo = volume_evolution(0.0, 0.0, rho_i, rho_j, V_i, V_j, m_i, m_j)
            for v in range(nv):
                dux = u[i, v, 0] - u[j, v, 0]
                duy = u[i, v, 1] - u[j, v, 1]
                ug = dux * gx + duy * gy
                div[i, v] += e_vol * ug
                drho_mass[i, v] += e_mass * ug
                dvol[i, v] += e_evo * ug
                vx, vy = monaghan_gingold_pair(dux, duy, dx, dy, r2, gx, gy, eta2, dim_factor)
                mg[i, v, 0] += vx * V_j
                mg[i, v, 1] += vy * V_j
                vx, vy = morris_pair(dux, duy, dx, dy, r2, gx, gy, eta2, dim_factor)
                morris[i, v, 0] += vx * V_j
                morris[i, v, 1] += vy * V_j
        for v in range(nv):
            div[i, v] *= -1.0 / rho_i


@njit(cache=True, parallel=True)
def density_diffusion(pos, vol, rho, grad_rho, nbr, count, lengths, par, n, mc, antuono):
    """The delta-SPH sums of the continuity equation without the factor ``delta h c0``:
    ``mc_i = sum_j psi^MC_ij . grad_i W_ij V_j`` (``molteni_colagrossi_pair``) and
    ``antuono_i = mc_i + sum_j [-(<grad rho>^L_i + <grad rho>^L_j) . grad_i W_ij] V_j``
    (``antuono_correction_pair``), ``grad_rho`` the renormalised density gradient."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n):
        rho_i = rho[i]
        s_mc = 0.0
        s_an = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            V_j = vol[j]
            s = molteni_colagrossi_pair(rho_i, rho[j], dx, dy, r2, gx, gy, eta2)
            s_mc += s * V_j
            s += antuono_correction_pair(grad_rho[i, 0], grad_rho[i, 1], grad_rho[j, 0], grad_rho[j, 1], gx, gy)
            s_an += s * V_j
        mc[i] = s_mc
        antuono[i] = s_an


@njit(cache=True, parallel=True)
def corrected_operators(pos, vol, mass, rho, f, u, nbr, count, lengths, par, n, corr, grad_u, grad_f, div, lap):
    """The corrected scheme's operators (docs/corrected_scheme.md) on a scalar field ``f`` and a
    vector field ``u``, from the pair functions the corrected right-hand side calls:

    - ``corr_i = L_i`` (``correction_matrix``) and ``grad_u_i = sum_j (u_j - u_i) (x) L_i grad_i W_ij V_j``;
    - ``grad_f_i = -rho_i sum_j c_ij L_i grad_i W_ij`` with ``c_ij`` = ``difference_momentum``:
      ``sum_j (f_j - f_i) L_i grad_i W_ij V_j`` (exact for linear ``f``);
    - ``div_i = -(1/rho_i) sum_j e_ij u_ij . L_i grad_i W_ij`` with ``e_ij`` = ``volume_continuity``;
    - ``lap_i = (2 / tr N_i) sum_j morris_pair(corrected_difference(u_ij, G_i)) V_j``
      (``laplacian_moment_pair`` for ``tr N_i``).
    """
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    for i in prange(n):
        b00 = 0.0
        b01 = 0.0
        b10 = 0.0
        b11 = 0.0
        r00 = 0.0
        r01 = 0.0
        r10 = 0.0
        r11 = 0.0
        tr = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            V_j = vol[j]
            b00 -= gx * V_j * dx
            b01 -= gx * V_j * dy
            b10 -= gy * V_j * dx
            b11 -= gy * V_j * dy
            du0 = u[j, 0] - u[i, 0]
            du1 = u[j, 1] - u[i, 1]
            r00 += du0 * gx * V_j
            r01 += du0 * gy * V_j
            r10 += du1 * gx * V_j
            r11 += du1 * gy * V_j
            tr += laplacian_moment_pair(dx, dy, r2, gx, gy, eta2) * V_j
        l00, l01, l10, l11 = correction_matrix(b00, b01, b10, b11)
        corr[i, 0, 0] = l00
        corr[i, 0, 1] = l01
        corr[i, 1, 0] = l10
        corr[i, 1, 1] = l11
        g00 = r00 * l00 + r01 * l01
        g01 = r00 * l10 + r01 * l11
        g10 = r10 * l00 + r11 * l01
        g11 = r10 * l10 + r11 * l11
        grad_u[i, 0, 0] = g00
        grad_u[i, 0, 1] = g01
        grad_u[i, 1, 0] = g10
        grad_u[i, 1, 1] = g11
        rho_i = rho[i]
        V_i = vol[i]
        m_i = mass[i]
        sx = 0.0
        sy = 0.0
        sd = 0.0
        lx = 0.0
        ly = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            cx = l00 * gx + l01 * gy
            cy = l10 * gx + l11 * gy
            V_j = vol[j]
            c = difference_momentum(f[i], f[j], rho_i, rho[j], V_i, V_j, m_i, mass[j])
            sx += c * cx
            sy += c * cy
            dux = u[i, 0] - u[j, 0]
            duy = u[i, 1] - u[j, 1]
            e = volume_continuity(0.0, 0.0, rho_i, rho[j], V_i, V_j, m_i, mass[j])
            sd += e * (dux * cx + duy * cy)
            ex, ey = corrected_difference(dux, duy, dx, dy, g00, g01, g10, g11)
            vx, vy = morris_pair(ex, ey, dx, dy, r2, gx, gy, eta2, dim_factor)
            lx += vx * V_j
            ly += vy * V_j
        grad_f[i, 0] = -rho_i * sx
        grad_f[i, 1] = -rho_i * sy
        div[i] = -sd / rho_i
        norm = 2.0 / tr if tr > 0.0 else 1.0
        lap[i, 0] = norm * lx
        lap[i, 1] = norm * ly


@njit(cache=True, parallel=True)
def viscous_operator(pos, vol, mass, rho, u, nbr, count, lengths, par, n, out):
    """The bound viscous pair term (any ``solver.registry`` viscosity, slot ``viscous_pair``)
    summed as the right-hand side sums it, on the vector fields ``u[:, v, :]``:
    ``out_i = sum_j visc_ij V_j``, so that the viscous acceleration is ``mu V_i / m_i`` times
    ``out_i`` (``rhs_template.pair_forces``). The slot call passes what the bound function
    declares (docs/schemes.md, section 6)."""
    h_inv, support2, norm_w, norm_grad, eta2, mu, dim_factor, diff_coef, rho0, c0, p_background = loop_parameters(par)
    nv = u.shape[1]
    for i in prange(n):
        rho_i = rho[i]
        V_i = vol[i]
        m_i = mass[i]
        for v in range(nv):
            out[i, v, 0] = 0.0
            out[i, v, 1] = 0.0
        for j, dx, dy, r2, gx, gy in pairs_with_gradient(i, pos, nbr, count, lengths, support2, h_inv, norm_grad,
                                                         kernel_dshape_over_q):
            V_j = vol[j]
            rho_j = rho[j]
            m_j = mass[j]
            for v in range(nv):
                dux = u[i, v, 0] - u[j, v, 0]
                duy = u[i, v, 1] - u[j, v, 1]
                vx, vy = viscous_pair(...)
                out[i, v, 0] += vx * V_j
                out[i, v, 1] += vy * V_j
