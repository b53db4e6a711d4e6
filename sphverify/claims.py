"""The claims registry: one entry per claim the toolkit judges. Every verdict row (operator
consistency, case expectations, refinement paths of the studies, CI thresholds) names the id
of its entry here, and its statement, source and tolerance come from that entry, so a row
cannot exist without a checkable source.

Each entry states

- ``statement``: the claim in words;
- ``source``: where a reader checks it: the lecture's slide title and the equation or sentence
  quoted (``LECTURE``), a paper with DOI and equation or section, or ``this toolkit`` and the
  derivation (docs/claims.md);
- ``quantity``: what is measured;
- ``expected``: the value derived from the source (derivations in docs/claims.md under the id);
- ``tolerance`` and ``tolerance_origin``: the bound and where it comes from, one of
  ``TOLERANCE_ORIGINS`` (a fixed band without an origin is refused by ``validate``);
- ``group``: ``lecture`` (the lecture's slides, or the paper a slide cites for the statement),
  ``toolkit`` (an expectation this toolkit adds: other literature, exact solutions, its own
  derivations) or ``regression`` (a band at one resolution or a measured value times a factor:
  it guards against change and verifies nothing).

Numeric parts used by the verdict code: ``expected_order`` / ``min_order`` (order claims along
a refinement path), ``floor_fraction`` (floor claims), ``exact`` (the metric's exact value for
a case expectation), ``low`` / ``high`` (bands), ``max_distance`` (the distance from the exact
value below which a line that no longer falls has converged to within the claim).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

LECTURE, TOOLKIT, REGRESSION = "lecture", "toolkit", "regression"
GROUPS = (LECTURE, TOOLKIT, REGRESSION)
GROUP_TITLES = {LECTURE: "Lecture claims", TOOLKIT: "Toolkit expectations", REGRESSION: "Regression guards"}

#: where a tolerance may come from; "exact" is round-off on an identity
TOLERANCE_ORIGINS = ("exact", "theory bound", "refinement estimate", "Richardson error bar", "measured baseline",
                     "order tolerance")

#: the lecture, as a reader finds it
LECTURE_REF = "Colagrossi, lecture 'Simulating free-surface viscous flows with SPH', CNR-INSEAN, Paris 2014"
QUINLAN = "Quinlan, Basa & Lastiwka 2006, Int. J. Numer. Meth. Engng 66, 2064, doi:10.1002/nme.1617"
CAL2009 = "Colagrossi, Antuono & Le Touze 2009, Phys. Rev. E 79, 056701, doi:10.1103/PhysRevE.79.056701"
CASL2011 = "Colagrossi, Antuono, Souto-Iglesias & Le Touze 2011, Phys. Rev. E 84, 026705, doi:10.1103/PhysRevE.84.026705"
ANTUONO2010 = "Antuono, Colagrossi, Marrone & Molteni 2010, Comput. Phys. Commun. 181, 532, doi:10.1016/j.cpc.2009.11.002"
NEGI2022 = ("Negi & Ramachandran 2022, 'Techniques for second order convergent weakly-compressible SPH schemes "
            "without boundaries', Phys. Fluids (arXiv:2107.11859)")
ORDER_TOLERANCE_NOTE = ("order tolerance 0.2: observed orders of SPH lines scatter by ~0.1 in the asymptotic range "
                        "(sphverify.convergence.DEFAULT_ORDER_TOLERANCE)")


@dataclass(frozen=True)
class Claim:
    id: str
    group: str
    statement: str
    source: str
    quantity: str
    expected: str
    tolerance: str
    tolerance_origin: str
    expected_order: float | None = None
    min_order: float | None = None
    floor_fraction: float = 0.5
    exact: float | None = None
    low: float | None = None
    high: float | None = None
    max_distance: float | None = None
    # "order" (converges along a path), "floor" (stalls at fixed h/dx), "band" (a regression band at
    # one resolution), "guard" (CI thresholds), "diagnostic" (shown, not judged), "check" (consistency)
    kind: str = "check"


def _lec(slide: str, quote: str) -> str:
    return f"lecture, slide '{slide}': \"{quote}\""


_CLAIMS = [
    # ---------------------------------------------------------------- operator consistency
    Claim("cons.interior-order", TOOLKIT,
          "inside a lattice every SPH operator converges at O(h^2) at fixed h/dx until the dx/h floor",
          f"{QUINLAN}, sec. 3 (smoothing error O(h^2) of a symmetric kernel; discretisation error set by dx/h)",
          "local order of the operator error (finest pair), box lattice, largest h/dx", "order 2",
          "|order - 2| < 0.3", "order tolerance"),
    Claim("cons.dx-h-floor", TOOLKIT,
          "at small h/dx the plain gradient's error saturates on a floor that falls as h/dx rises",
          f"{QUINLAN}, sec. 3 (discretisation error depends on dx/h only)",
          "local order at the finest resolution per h/dx", "order -> 0 at h/dx 1, order near 2 at the largest h/dx",
          "order < 0.5 at h/dx 1 and > 1.5 at the largest", "order tolerance"),
    Claim("cons.fixed-h-slope", TOOLKIT, "at fixed h the plain gradient's error falls as h/dx rises",
          f"{QUINLAN}, sec. 3", "slope of log error against log h/dx at fixed h", "< 0", "sign only", "exact"),
    Claim("cons.slab-interior", LECTURE,
          "below the surface layer the symmetric gradient (exact volumes) converges at O(h^2); the Hamiltonian "
          "gradient with summation density does not, its neighbours in the surface layer carrying the "
          "underestimated density",
          _lec("SPH schemes / SPH formulation through Volume Estimation",
               "rho_i = sum_j m_j W_ij  :( Free-surface flows"),
          "order (max norm) in the slab deeper than one support, grad-sym and grad-ham, h/dx 2",
          "grad-sym 2; grad-ham < 1 (no convergence)", "|grad-sym - 2| < 0.5; grad-ham < 1", "order tolerance"),
    Claim("cons.eta-floor", TOOLKIT,
          "with eta^2 = 0.01 h^2 the Laplacian's error floors at the eta bias delta |lap p|, independent of h and h/dx",
          "this toolkit: sphverify.consistency.study.eta_bias (delta = 1 - int F q^5/(q^2 + eta^2/h^2) / int F q^3)",
          "the floor c of the fit e = a h^2 + c of the Laplacian error (RMS), h/dx 2 and the largest",
          "delta k^2 (docs/claims.md#cons.eta-floor)", "within 10 % of delta k^2 at both h/dx",
          "refinement estimate"),
    Claim("cons.perturbed", TOOLKIT,
          "on a perturbed lattice at fixed h/dx the forms without zeroth-order consistency (symmetric gradient, I2) "
          "grow like 1/h; the plain gradient stays bounded; the renormalised gradient keeps O(h^2)",
          f"{QUINLAN}, sec. 4 (irregular particles: the dx/h term eps (dx/h)^2 / h)",
          "orders of grad-sym, I2, grad-plain, grad-renorm, h/dx 2",
          "-1, -1, >= 0, 2", "|sym + 1|, |I2 + 1| < 0.3; plain > -0.3; |renorm - 2| < 0.3", "order tolerance"),
    Claim("cons.eps-path", TOOLKIT,
          "along h ~ dx^(1-eps) the symmetric gradient on a perturbed lattice converges at order 2 eps/(1-eps) - 1",
          f"this toolkit, from {QUINLAN} sec. 4: eps (dx/h)^2 / h along h ~ dx^(1-eps) (docs/claims.md#cons.eps-path)",
          "order of grad-sym along the path", "2 eps/(1-eps) - 1", "+-0.3", "order tolerance"),
    Claim("cons.I2-interior", LECTURE, "inside the fluid I2 vanishes",
          _lec("Smoothed differential operators / Galilean Invariance", "I_2 = int_Omega grad W(r - r*; h) dV* = 0"),
          "max |I2| inside the box lattice, every sweep", "0", "< 1e-9 (round-off of sums of O(1/h) terms)", "exact"),
    Claim("cons.I4-interior", LECTURE, "inside the fluid I4 vanishes (on a lattice: down to a dx/h floor)",
          _lec("Smoothed differential operators / Galilean Invariance",
               "I_4 = I - int_Omega r* (x) grad W(r - r*; h) dV* = 0"),
          "RMS |I4| inside the box lattice at the finest resolution, per h/dx", "0 (a dx/h floor falling with h/dx)",
          "< 1e-3 at the largest h/dx", "measured baseline"),
    Claim("cons.I2-surface", LECTURE, "close to the free surface I2 is not zero: it carries the O(1/h) of the gradient",
          _lec("Smoothed differential operators / Galilean Invariance",
               "<grad u(r)> = O(1/h) close to the free-surface ... Close to the free surface I_2 and I_4 are not zero"),
          "order of max |I2| in the surface layer, h/dx 2", "-1 (O(1/h))", "+-0.15", "order tolerance"),
    Claim("cons.I4-surface", LECTURE, "close to the free surface I4 is not zero; it is dimensionless, so O(1)",
          _lec("Smoothed differential operators / Galilean Invariance",
               "Close to the free surface I_2 and I_4 are not zero and the Galilean Invariance is not respected anymore"),
          "order of max |I4| in the surface layer; its value", "order 0, value O(1) (> 0.1)",
          "|order| < 0.3", "order tolerance"),
    Claim("cons.div-surface-pointwise", LECTURE, "the divergence is locally inconsistent at the free surface: O(1) error",
          _lec("Smoothed differential operators / Consistency of the velocity divergence operator", "Local inconsistency"),
          "order of the max pointwise <div u> error in the surface layer", "0", "|order| < 0.3", "order tolerance"),
    Claim("cons.div-weak", LECTURE, "close to the free surface the divergence converges in a weak sense at O(h)",
          _lec("Smoothed differential operators / Galilean Invariance",
               "<div u(r)> = O(h)  Close to the free-surface (in a weak sense)"),
          "order of |sum V p <div u> - int p div u| per h/dx >= 2", ">= 1", "order > 0.9", "order tolerance"),
    Claim("cons.by-parts", LECTURE,
          "the symmetric gradient and the difference divergence are adjoint: sum V p <div u> = -sum V u.<grad p>",
          _lec("Smoothed differential operators / Energy conservation with smoothed operator",
               "int <grad p>.u dV = - int p <Div(u)> dV + int p u.n dS = 0"),
          "max |sum V p <div u> + sum V u.<grad p>_sym|", "0", "< 1e-10", "exact"),
    Claim("cons.mg-interior-limit", LECTURE, "inside, MG tends to mu lap u + 2 mu grad div u at O(h^2)",
          _lec("Smoothed viscous terms / Consistency inside the fluid domain",
               "lim_{h->0} <div V>^MG = mu lap u + 2 mu grad div(u)  Far from the free surface !!"),
          "local order of MG (eta = 0) against its limit, u-even, largest h/dx", "2", "+-0.3", "order tolerance"),
    Claim("cons.morris-interior-limit", LECTURE, "inside, Morris tends to mu lap u at O(h^2)",
          _lec("Smoothed viscous terms / Consistency inside the fluid domain", "lim_{h->0} <div V>^Mo = mu lap u"),
          "local order of Morris (eta = 0) against mu lap u, u-even, largest h/dx", "2", "+-0.3", "order tolerance"),
    Claim("cons.mg-not-laplacian", LECTURE, "with div u != 0 MG is not mu lap u: it differs by 2 mu grad div u, O(1)",
          _lec("Smoothed viscous terms / Consistency inside the fluid domain",
               "lim_{h->0} <div V>^MG = mu lap u + 2 mu grad div(u)"),
          "RMS of MG - mu lap u (u-even) at the finest, against MG's error to its own limit",
          "2 RMS(grad div u) = 2 k^2, O(1)", "> 10x MG's error to its limit", "theory bound"),
    Claim("cons.viscous-surface-normal", LECTURE,
          "where normal velocity gradients exist both viscous terms are singular, O(1/h), at the free surface",
          _lec("Smoothed viscous terms / Global consistency",
               "The viscous terms are singular at the free surface when normal velocity gradients exist"),
          "order of MG and Morris (max) in the slab's surface layer, u-odd and u-potential (du/dn != 0)", "-1",
          "< -0.85", "order tolerance"),
    Claim("cons.viscous-surface-none", LECTURE, "without velocity gradients neither viscous term is singular",
          _lec("Smoothed viscous terms / Global consistency",
               "The viscous terms are singular at the free surface when normal velocity gradients exist"),
          "order of MG and Morris in the surface layer, u-shear (grad u = 0 at the surface)", "0 (bounded)",
          "|order| < 0.3", "order tolerance"),
    Claim("cons.viscous-surface-tangential", TOOLKIT,
          "for a field with tangential strain but no normal gradient (u-even: du/dn = 0, du_x/dx != 0, div u != 0) "
          "the lecture's condition is not met; MG is still O(1/h) (its pair term weighs the strain r.D.r), Morris is "
          "bounded (its pair term weighs du/dn)",
          "this toolkit: the truncated-support moments of the MG and Morris sums (docs/claims.md#cons.viscous-surface-tangential)",
          "order of MG and Morris in the slab's surface layer, u-even", "MG -1, Morris 0",
          "MG < -0.85, |Morris| < 0.3", "order tolerance"),
    Claim("cons.mg-power", LECTURE,
          "MG's viscous power tends to -int V:D, i.e. 2 mu D:D for div u = 0 (disc, u = (x, -y))",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^MG . u dV = - int V:D dV + mu O(h)"),
          "power / int 2 mu D:D, extrapolated h -> 0 (disc, h/dx 2)", "1",
          "+-5 %: the infinite-lattice limit's eta bias and anisotropy (1.022 at h/dx 2, lattice_dissipation_limit)",
          "theory bound"),
    Claim("cons.morris-power", LECTURE,
          "Morris's viscous power tends to -mu int |grad u|^2: half of 2 mu D:D for u = (x, -y)",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^Mo . u dV = - mu int ||grad u||^2 dV + mu O(h)"),
          "power / int 2 mu D:D, extrapolated (disc, h/dx 2); power / mu int |grad u|^2 (finest)",
          "1/2 (|grad u|^2 = 2, 2 D:D = 4); 1", "+-5 % (eta bias 1.6 % and O(h) extrapolation)", "theory bound"),
    Claim("cons.mg-rotation", LECTURE, "MG does not dissipate a rigid rotation (Galilean invariant)",
          _lec("Smoothed differential operators / Smoothed viscous terms", "Monaghan & Gingold: ... Galilean Invariance :)"),
          "max |MG power|, disc, u = (-y, x)", "0 ((u_j - u_i).(r_j - r_i) = 0 pairwise)", "< 1e-8", "exact"),
    Claim("cons.morris-rotation", LECTURE,
          "Morris dissipates a rigid rotation at -mu int |grad u|^2 = 2 mu pi R^2 on the unit disc (not Galilean invariant)",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^Mo . u dV = - mu int ||grad u||^2 dV + mu O(h); Morris: Galilean Invariance :("),
          "Morris power / (2 mu pi R^2) at the finest, disc, u = (-y, x)", "1 (|grad u|^2 = 2 on the unit disc)",
          "+-5 % (eta bias 1.6 % and the O(h) surface term)", "theory bound"),
    Claim("cons.slab-potential-power", LECTURE,
          "for a potential wave mode MG dissipates 2 mu D:D and Morris half of it (|grad u|^2 = D:D when grad u is symmetric)",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^Mo . u dV = - mu int ||grad u||^2 dV + mu O(h)"),
          "extrapolated power / int 2 mu D:D, slab, u-potential, MG and Morris", "1, 1/2",
          "MG +-5 %, Morris +-0.025 (the eta bias 1.6 % and O(h) extrapolation)", "theory bound"),
    Claim("cons.mg-power-divergent", LECTURE,
          "with div u != 0 MG dissipates int V:D with V = lambda tr(D) 1 + 2 mu D and lambda = mu, i.e. "
          "int (2 mu D:D + mu (div u)^2)",
          _lec("Smoothed viscous terms / Global consistency and Energy conservation for free-surface flow",
               "V = lambda tr D 1 + 2 mu D; int <div V>^MG . u dV = - int V:D dV + mu O(h)") +
          "; lambda = mu from 'lim <div V>^MG = mu lap u + 2 mu grad div(u)' (docs/claims.md#cons.mg-power-divergent)",
          "MG power / int (2 mu D:D + mu (div u)^2), slab, u-even (finest)", "1",
          "+-5 % (eta bias and O(h) surface term)", "theory bound"),
    # ---------------------------------------------------------------- Taylor-Green
    Claim("tg.fixed-hdx-floor", TOOLKIT,
          "at fixed h/dx the velocity error falls at O(h^2) until it stalls at a dx/h floor",
          f"{QUINLAN}, sec. 3 (O(h^2) smoothing error; a discretisation floor set by dx/h)",
          "local orders of the L1 velocity error along the fixed-h/dx path",
          "finest local order below half the theory order 2 (the floor); its level reported",
          "finest local order < 0.5 x 2", "theory bound", expected_order=2.0, kind="floor"),
    Claim("tg.path-order", TOOLKIT,
          "along h ~ dx^0.75 the velocity error converges at dx^1.5 (h^2 with h ~ dx^0.75; the dx/h floor falls too)",
          f"{QUINLAN}, sec. 3: O(h^2) smoothing error, h ~ dx^(1 - eps), eps = 0.25",
          "observed order of the L1 velocity error against dx", "1.5", ORDER_TOLERANCE_NOTE, "order tolerance",
          expected_order=1.5, kind="order"),
    Claim("tg.corrected-order", TOOLKIT,
          "the corrected scheme converges at second order at fixed h/dx (first-order consistent operators)",
          NEGI2022 + ", abstract and sec. 1", "observed order of the discretisation error against dx", "2",
          ORDER_TOLERANCE_NOTE, "order tolerance", expected_order=2.0, kind="order"),
    Claim("tg.quick-diagnostic", REGRESSION,
          "a short coarse run (t = 0.1, res 16-32): not in the asymptotic range; its orders are shown, not judged",
          "this toolkit: the CI study of reference_data/thresholds.toml",
          "observed order of the L1 velocity error", "none (a regression study)", "none", "measured baseline",
          kind="diagnostic"),
    Claim("tg.decay-rate", TOOLKIT,
          "the fitted decay rate of the maximum speed tends to the exact b = -8 pi^2 / Re",
          "exact solution of the Taylor-Green vortex (Taylor & Green 1937, doi:10.1098/rspa.1937.0036)",
          "|decay_rate_ratio - 1| along the study's paths", "0, converging at order >= 1",
          "order >= 1 (half the smoothing order 2); within 0.05 no order is resolvable: the fixed-h/dx floor of "
          "the same study's velocity error (0.03, claim tg.fixed-hdx-floor) plus the O(Ma^2) compressibility "
          "part (0.02 at Ma 0.1, docs/cases.md)", "refinement estimate",
          expected_order=2.0, min_order=1.0, exact=1.0, max_distance=0.05, kind="order"),
    # ---------------------------------------------------------------- oscillating drop
    Claim("drop.period.fixed-hdx", LECTURE,
          "at fixed h/dx the drop's period error stalls at a dx/h floor: consistency at a free surface needs "
          "h -> 0 and dx/h -> 0 together",
          _lec("SPH: From the Discrete Level to Continuum", "N -> infinity, W_ij -> delta_ij") +
          f"; the floor at fixed h/dx: {QUINLAN}, sec. 3",
          "local orders of |period / ODE period - 1| along the fixed-h/dx path",
          "finest local order below half the O(h) order 1: a floor, its level reported",
          "finest local order < 0.5 x 1", "theory bound", expected_order=1.0, kind="floor"),
    Claim("drop.period.path", LECTURE,
          "along h/dx = 1.5 (res/8)^0.25 (h ~ dx^0.75, dx/h -> 0) the period error converges",
          _lec("SPH: From the Discrete Level to Continuum", "N -> infinity, W_ij -> delta_ij") +
          f"; integrated quantities at a free surface O(h): {CAL2009}",
          "observed order of |period / ODE period - 1| against dx over the whole path",
          "0.75 (O(h) with h ~ dx^0.75)",
          ORDER_TOLERANCE_NOTE + "; below ~1e-3 the period carries a Mach-dependent part (measured: Ma 0.1 -> "
          "0.05 shifts it by -7e-4 at h/dx 2, res 24, and -1.2e-3 on the path at res 16), so finer points "
          "resolve no order at Ma 0.1", "order tolerance", expected_order=0.75, kind="order"),
    Claim("drop.semi-axis", LECTURE,
          "the semi-axis error (RMS over the run against the ellipse ODE) converges along the study's paths",
          f"integrated quantities at a free surface O(h): {CAL2009} (cited by the lecture, slide 'Smoothed "
          "differential operators / Galilean Invariance'); exact reference: the ellipse ODE "
          "(sphverify.references.oscillating_drop)",
          "order of the time-RMS of |a - a_exact| / R along each path", "1 at fixed h/dx until the floor; 0.75 on the path",
          "order >= 0.55 (0.75 - the order tolerance) on the growing-h/dx path; fixed-h/dx paths shown", "order tolerance",
          expected_order=0.75, exact=0.0, kind="order"),
    Claim("drop.mg-power", LECTURE, "MG dissipates 2 mu D:D for the drop's u = A (x, -y) (div u = 0)",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^MG . u dV = - int V:D dV + mu O(h)"),
          "|viscous power / (4 mu A^2 pi a b) - 1|, time-integrated", "ratio 1, the distance O(h)",
          "order >= 0.5 (O(h), minus half); converged if within 0.03 when the line stops falling (the "
          "infinite-lattice limit 1.022 at h/dx 2: eta bias and anisotropy, lattice_dissipation_limit)", "theory bound",
          expected_order=1.0, min_order=0.5, exact=1.0, max_distance=0.03, kind="order"),
    Claim("drop.morris-power", LECTURE, "Morris dissipates half of 2 mu D:D for u = A (x, -y) (|grad u|^2 = 2 A^2 = D:D)",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^Mo . u dV = - mu int ||grad u||^2 dV + mu O(h)"),
          "|viscous power / (4 mu A^2 pi a b) - 1/2|", "ratio 1/2, the distance O(h)",
          "order >= 0.5; converged if within 0.01 when the line stops falling (the infinite-lattice limit "
          "0.4925 at h/dx 2)", "theory bound",
          expected_order=1.0, min_order=0.5, exact=0.5, max_distance=0.01, kind="order"),
    Claim("drop.energy-decay", TOOLKIT, "with MG the drop's energy decays at the viscous ellipse model's rate",
          "this toolkit: the viscous affine model (sphverify.references.oscillating_drop), exact at leading order in 1/Re",
          "energy_decay_ratio at the finest run", "1",
          "+-10 %: the model neglects the surface boundary layer, O(Re^-1/2) = 0.1 at Re 100", "theory bound",
          exact=1.0, low=0.9, high=1.1, kind="band"),
    # ---------------------------------------------------------------- elliptical drop (peer codes' test)
    Claim("edrop.semi-axis", TOOLKIT,
          "the elliptical drop's semi-axis error against the ellipse ODE (Omega = 0) converges at O(h)",
          "exact reference: Monaghan 1994, J. Comput. Phys. 110, 399, doi:10.1006/jcph.1994.1034, sec. 4 (the "
          f"ellipse ODE); integrated quantities at a free surface O(h): {CAL2009}",
          "observed order of |a - a_exact| / R against dx", "1", ORDER_TOLERANCE_NOTE, "order tolerance",
          expected_order=1.0, kind="order"),
    # ---------------------------------------------------------------- standing wave
    Claim("wave.mg-decay", LECTURE,
          "with MG the wave's energy and elevation decay at the exact linearised rate (MG dissipates 2 mu D:D)",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^MG . u dV = - int V:D dV + mu O(h)") + "; exact rate: the linearised initial-value "
          "solution (sphverify.references.standing_wave, Prosperetti 1981, doi:10.1063/1.863522)",
          "|decay rate ratio - 1| along the study's resolutions", "0, falling at O(h) (order >= 0.5)",
          "order >= 0.5 (the O(h) surface term, minus half); converged if within 0.05 when the line stops falling "
          "(the O(Re^-1/2) boundary-layer part at Re 100 is 0.1: half of it)", "theory bound",
          expected_order=1.0, min_order=0.5, exact=1.0, max_distance=0.05, kind="order"),
    Claim("wave.morris-decay", LECTURE,
          "with Morris the wave's elevation decays at half the exact rate: for a potential flow |grad u|^2 = D:D, half of 2 D:D",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^Mo . u dV = - mu int ||grad u||^2 dV + mu O(h)"),
          "|decay_rate_elevation_ratio - 1/2| along the study's resolutions", "0, falling at O(h)",
          "order >= 0.5; converged if within 0.05 when the line stops falling (the boundary-layer part, as for MG)",
          "theory bound", expected_order=1.0, min_order=0.5, exact=0.5, max_distance=0.05, kind="order"),
    Claim("wave.decay.fixed-hdx", LECTURE,
          "at fixed h/dx the wave's decay-rate error stalls at a dx/h floor (consistency at a free surface needs "
          "h -> 0 and dx/h -> 0 together)",
          _lec("SPH: From the Discrete Level to Continuum", "N -> infinity, W_ij -> delta_ij") +
          f"; the floor at fixed h/dx: {QUINLAN}, sec. 3",
          "local orders of |elevation-fit decay rate / exact - 1| along the fixed-h/dx path (MG, Re 100)",
          "finest local order below half the O(h) order 1: a floor", "finest local order < 0.5 x 1",
          "theory bound", expected_order=1.0, kind="floor"),
    Claim("wave.decay.path", LECTURE,
          "along h/dx = 1.5 (res/20)^0.25 (h ~ dx^0.75) the wave's decay-rate error converges",
          _lec("Smoothed viscous terms / Energy conservation for free-surface flow",
               "int <div V>^MG . u dV = - int V:D dV + mu O(h)") + "; exact rate: the linearised initial-value "
          "solution (Prosperetti 1981, doi:10.1063/1.863522)",
          "observed order of |elevation-fit decay rate / exact - 1| against dx", "0.75 (O(h) with h ~ dx^0.75)",
          ORDER_TOLERANCE_NOTE + "; within 0.01 (the O((kA)^2) nonlinear part at kA 0.1) no order is resolvable",
          "order tolerance", expected_order=0.75, max_distance=0.01, kind="order"),
    Claim("wave.frequency", TOOLKIT, "the wave's frequency tends to the exact linearised one",
          "exact linearised initial-value solution (sphverify.references.standing_wave)",
          "|frequency_ratio - 1| along the study's resolutions", "0",
          "order >= 0.5; converged if within 0.01 when the line stops falling (O(kA^2) = 1 % nonlinear shift at kA 0.1)",
          "theory bound", expected_order=1.0, min_order=0.5, exact=1.0, max_distance=0.01, kind="order"),
    Claim("wave.fit-agreement", TOOLKIT, "the energy fit and the elevation fit of the decay rate agree",
          "this toolkit: two estimators of one rate (sphverify.cases.standing_wave)",
          "decay_rate_fits_disagreement along the study's resolutions", "0",
          "order >= 0.5; converged if within 0.03 when the line stops falling (the fits' spread over one period's "
          "window, measured baseline)", "measured baseline",
          expected_order=1.0, min_order=0.5, exact=0.0, max_distance=0.03, kind="order"),
    # ---------------------------------------------------------------- hydrostatic column
    Claim("hydro.antuono-pressure", LECTURE,
          "with Antuono's delta-SPH diffusion the column keeps its hydrostatic pressure",
          f"the lecture cites {ANTUONO2010} for delta-SPH (slide 'Theoretical Analysis for free-surface and interfacial "
          "flows', ref. 4); the hydrostatic test is that paper's, sec. 5",
          "interior pressure error / (rho0 g H) along the study's resolutions", "0, falling with resolution",
          "order >= 0.5; converged if within 0.01 (the O(Ma^2) compressibility part at Ma 0.1); at one "
          "resolution the same 1 % as a regression band", "theory bound",
          expected_order=1.0, min_order=0.5, exact=0.0, max_distance=0.01, low=0.0, high=0.01, kind="order"),
    Claim("hydro.antuono-still", LECTURE, "with Antuono's delta-SPH diffusion the particles stay in place",
          f"{ANTUONO2010}, sec. 5 (cited by the lecture, ref. 4)",
          "largest displacement / H at the finest run", "0",
          "< 1 % of H (a dx-scale drift, dx = H/20, would be 5 %)", "theory bound", exact=0.0, low=0.0, high=0.01,
          kind="band"),
    Claim("hydro.mc-drift", LECTURE, "with Molteni-Colagrossi diffusion particles near the surface drift",
          f"{ANTUONO2010}, sec. 5, cited by the lecture, ref. 4 (the Molteni-Colagrossi term is not zero on the "
          "hydrostatic state)",
          "largest displacement / H at the finest run", "> 0 (a visible drift)",
          "> 0.1 % of H (10x the undiffused column's measured 2.5e-5)", "measured baseline", low=1e-3,
          high=math.inf, kind="band"),
    # ---------------------------------------------------------------- CI thresholds (regression guards)
    Claim("ci.taylor-green", REGRESSION, "the quick Taylor-Green study's errors stay where they were measured",
          "this toolkit: reference_data/thresholds.toml (values measured 2026-12-13)",
          "velocity and pressure errors, energy residual, decay-rate ratio", "the measured values",
          "1.5x the measured value", "measured baseline", kind="guard"),
    Claim("ci.free-surface", REGRESSION, "the quick free-surface studies' errors stay where they were measured",
          "this toolkit: reference_data/thresholds_free_surface.toml (values measured 2026-12-13/16)",
          "displacements, pressure errors, semi-axis error of the quick hydrostatic and drop studies",
          "the measured values", "1.5x the measured value", "measured baseline", kind="guard"),
]

CLAIMS: dict[str, Claim] = {c.id: c for c in _CLAIMS}


def claim(claim_id: str) -> Claim:
    """The registry entry; KeyError naming the known ids."""
    try:
        return CLAIMS[claim_id]
    except KeyError:
        raise KeyError(f"claim {claim_id!r} is not in sphverify.claims; known: {', '.join(sorted(CLAIMS))}") from None


def validate(c: Claim) -> list[str]:
    """What is missing from an entry (empty when it is complete)."""
    problems = []
    for name in ("statement", "source", "quantity", "expected", "tolerance"):
        if not str(getattr(c, name)).strip():
            problems.append(f"{c.id}: no {name}")
    if c.group not in GROUPS:
        problems.append(f"{c.id}: group {c.group!r} not in {GROUPS}")
    if c.tolerance_origin not in TOLERANCE_ORIGINS:
        problems.append(f"{c.id}: tolerance origin {c.tolerance_origin!r} not in {TOLERANCE_ORIGINS}")
    if c.group == LECTURE and "lecture" not in c.source:
        problems.append(f"{c.id}: a lecture claim must quote the lecture (or name the paper a slide cites)")
    if c.group != REGRESSION and not ("doi:" in c.source or "lecture" in c.source or "this toolkit" in c.source
                                      or "arXiv" in c.source or "sphverify." in c.source):
        problems.append(f"{c.id}: source {c.source!r} is not checkable (slide, DOI, arXiv or 'this toolkit')")
    if c.kind == "band" and (c.low is None or c.high is None):
        problems.append(f"{c.id}: a band without low/high")
    if c.kind in ("order", "floor") and c.expected_order is None:
        problems.append(f"{c.id}: an order claim without expected_order")
    return problems


@dataclass(frozen=True)
class Expectation:
    """A case's claim on one of its metrics: ``claim`` is the id of its entry in
    ``sphverify.claims`` (statement, source, exact value, expected order or band and the
    tolerance's origin), judged on the runs matching ``where``; runs shorter than
    ``min_t_end`` are INCONCLUSIVE (too little signal for the metric)."""

    claim: str
    metric: str
    where: tuple = ()  # ((option, value), ...)
    min_t_end: float = 0.0
    only_paths: tuple = ()  # names of the study's paths it applies to (default: all)
