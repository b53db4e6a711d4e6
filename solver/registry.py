"""One registry per component kind: the only place that lists the solver's component names.

Kinds: ``kernels``, ``schemes``, ``viscosities``, ``diffusions``, ``shiftings``, ``walls``,
``integrators``. Each entry owns

- ``name``: the string the command line and the study files use (``--viscosity mg``);
- ``cls``: the frozen dataclass that is the component (``entry.build(...)`` makes one);
- ``slots``: the ``@njit`` pair functions it binds into the generated pair loop, by slot
  (``viscous_pair``, ``momentum_coefficient``, ...), and ``prepasses``: the extra loops of the
  generated module it runs per right-hand side;
- ``signature(slot)``: the declared arguments the loop passes to its function in that slot.
  The generator (``solver.specialise``) writes each slot call from the bound function's
  parameters, which must be loop variables the slot offers (``SLOTS``); a function asking for
  anything else is refused when the registry is built, naming it;
- ``options``: which run option (``sphverify.config`` name) each class parameter comes from,
  beyond the case's ``mu`` of a physical viscosity;
- its traits: ``is_physical_viscosity`` (a material viscosity: its time-step limit and the
  viscous reference solution apply), ``needs_walls``, ``needs_free_surface`` (a
  free-surface detection pass), ``conserves_angular_momentum`` and ``extra_passes`` (cost:
  neighbour passes per right-hand side beyond the pair loop).

Readers: ``choices(kind)`` (the accepted names, for the command line), ``entry(kind, name)``
(a clear ``ValueError`` naming the kind and the accepted names), ``entry_of(component)`` (the
entry of a component object), ``is_physical_viscosity(name)``.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Callable, Mapping

from solver import integrators as _integrators
from solver import kernels as _kernels
from solver import physics as _physics
from solver import walls as _walls


@dataclass(frozen=True)
class Slot:
    """A call site of the generated pair loop: the template's binding name and the loop
    variables it offers (what a bound function's parameters may name)."""

    binding: str
    offers: tuple
    returns: int
    doc: str


# The loop variables each slot offers (rhs_template.pair_forces defines them; the names follow
# docs/schemes.md: ``u_ij = (dux, duy)``, ``r_ij = (dx, dy)``, ``grad_i W_ij = (gx, gy)``).
_PARTICLE_PAIR = ("p_i", "p_j", "rho_i", "rho_j", "V_i", "V_j", "m_i", "m_j")
SLOTS: Mapping[str, Slot] = MappingProxyType({s.binding: s for s in (
    Slot("kernel_shape", ("q",), 1, "kernel shape f(q), W = sigma/h^d f(q)"),
    Slot("kernel_dshape_over_q", ("q",), 1, "f'(q)/q, grad_i W_ij = sigma/h^(d+2) f'(q)/q r_ij"),
    Slot("momentum_coefficient", _PARTICLE_PAIR, 1, "c_ij of du_i/dt = sum_j c_ij grad_i W_ij"),
    Slot("evolution_coefficient", _PARTICLE_PAIR, 1, "e_ij of dq_i/dt = sum_j e_ij u_ij . grad_i W_ij"),
    Slot("viscous_pair", ("dux", "duy", "dx", "dy", "r2", "gx", "gy", "eta2", "dim_factor", "rho_i", "rho_j",
                          "V_i", "V_j", "m_i", "m_j", "rho0"), 2,
         "vector v_ij of a_i = (mu V_i / m_i) sum_j v_ij V_j"),
    Slot("pressure_of", ("rho", "rho0", "c0", "p_background"), 1, "the equation of state p(rho)"),
)})


def parameters(function) -> tuple:
    """The parameter names of a pair function (jitted or plain)."""
    return tuple(inspect.signature(getattr(function, "py_func", function)).parameters)


def slot_call(binding: str, function) -> str:
    """The call the generated loop makes in ``binding``'s slot: ``binding(a, b, ...)`` with the
    bound function's own parameters, each of which the slot must offer (ValueError naming the
    function and the parameter otherwise)."""
    slot = SLOTS[binding]
    args = parameters(function)
    unknown = [a for a in args if a not in slot.offers]
    if unknown:
        name = getattr(getattr(function, "py_func", function), "__name__", repr(function))
        raise ValueError(f"{binding}: {name} asks for {', '.join(unknown)}, which the pair loop does not offer "
                         f"there; it offers {', '.join(slot.offers)}")
    return f"{binding}({', '.join(args)})"


@dataclass(frozen=True)
class Entry:
    """One component of one kind (module docstring)."""

    kind: str
    name: str
    cls: type
    summary: str
    slots: Mapping[str, Callable] = field(default_factory=dict)
    prepasses: tuple = ()
    is_physical_viscosity: bool = False
    needs_walls: bool = False
    needs_free_surface: bool = False
    conserves_angular_momentum: bool = True
    extra_passes: int = 0
    component: object = None  # a ready instance where the entry is one (the schemes)
    options: Mapping[str, str] = field(default_factory=dict)  # class parameter -> run option it comes from

    def signature(self, binding: str) -> tuple:
        """The declared arguments of this entry's function in slot ``binding``."""
        return parameters(self.slots[binding])

    def build(self, *args, **kwargs):
        """The component (the registered instance for a scheme)."""
        return self.component if self.component is not None else self.cls(*args, **kwargs)

    def from_options(self, options, **extra):
        """The component from run options (``options[name]`` or ``options.name``) by ``options``,
        plus ``extra`` (e.g. the case's ``mu``)."""
        get = options.__getitem__ if isinstance(options, Mapping) else lambda k: getattr(options, k)
        return self.build(**{p: get(o) for p, o in self.options.items()}, **extra)


class Kind(Mapping):
    """The entries of one kind, by name, in their registration order."""

    def __init__(self, kind: str, entries, optional: bool):
        self.kind = kind
        self.optional = optional  # "none" is accepted (the component is off)
        self._entries = {e.name: e for e in entries}
        for e in entries:
            for binding, function in e.slots.items():
                slot_call(binding, function)  # refuses an undeclared argument now, not in the loop

    def __getitem__(self, name):
        try:
            return self._entries[name]
        except KeyError:
            raise ValueError(f"{self.kind}: unknown {self.kind} {name!r}; accepted: {', '.join(self.choices())}") \
                from None

    def __iter__(self):
        return iter(self._entries)

    def __len__(self):
        return len(self._entries)

    def __contains__(self, name):
        return name in self._entries

    def choices(self) -> tuple:
        """The accepted names, ``"none"`` first where the component may be off."""
        return (("none",) if self.optional else ()) + tuple(self._entries)


P = _physics

kernels = Kind("kernel", [
    Entry("kernel", k.name, k, (k.__doc__ or "").strip().splitlines()[0],
          slots={"kernel_shape": k.shape, "kernel_dshape_over_q": k.dshape_over_q})
    for k in _kernels.KERNELS.values()], optional=False)

schemes = Kind("scheme", [
    Entry("scheme", s.name, P.Scheme, s.description, component=s,
          slots={"momentum_coefficient": s.momentum, "evolution_coefficient": s.evolution},
          prepasses=("correction_terms",) if s.corrected else (),
          # central pair forces (docs/schemes.md section 5); the corrected scheme's L_i grad W is not
          conserves_angular_momentum=not s.corrected, extra_passes=int(s.corrected))
    for s in P.ALL_SCHEMES.values()], optional=False)

def _viscosity(cls, summary, **traits) -> Entry:
    """A viscosity entry: its name, pair function and angular-momentum trait are the class's own."""
    return Entry("viscosity", cls.name, cls, summary, slots={"viscous_pair": cls.pair},
                 conserves_angular_momentum=cls.conserves_angular_momentum, **traits)


viscosities = Kind("viscosity", [
    _viscosity(P.MonaghanGingoldViscosity, "Monaghan & Gingold (1983); tends to mu lap u + 2 mu grad div u",
               is_physical_viscosity=True),
    _viscosity(P.MorrisViscosity, "Morris, Fox & Zhu (1997); tends to mu lap u", is_physical_viscosity=True),
    _viscosity(P.ArtificialViscosity, "Monaghan's artificial viscosity: MG with mu = alpha h c0 rho0 / (2 (d+2))",
               options={"alpha": "alpha"}),
    # a pre-pass (L_i, G_i, tr N_i); order 4 adds two passes of pre-pass + pair loop per RHS
    _viscosity(P.CorrectedLaplacianViscosity,
               "corrected Laplacian (Morris pair of u_ij - G_i r_ij, normalised by 2 / tr N_i)",
               prepasses=("correction_terms",), is_physical_viscosity=True, extra_passes=1,
               options={"order": "laplacian_order"}),
    _viscosity(P.EspanolRevengaViscosity,
               "Espanol & Revenga (2003), transport-velocity form (Adami et al. 2013, eq. 8); tends to mu lap u",
               is_physical_viscosity=True),
], optional=True)

diffusions = Kind("diffusion", [
    Entry("diffusion", "molteni-colagrossi", P.MolteniColagrossiDiffusion, "Molteni & Colagrossi (2009)",
          options={"delta": "delta"}),
    Entry("diffusion", "antuono", P.AntuonoDiffusion,
          "Antuono et al. (2010): MC with the renormalised density gradients of a pre-pass",
          prepasses=("renormalised_gradient",), extra_passes=1, options={"delta": "delta"}),
    Entry("diffusion", "antuono-lagged", P.LaggedAntuonoDiffusion,
          "Antuono's form, the gradients of the previous evaluation (accumulated in the pair loop)",
          options={"delta": "delta"}),
], optional=True)

shiftings = Kind("shifting", [
    Entry("shifting", "delta-plus", P.DeltaPlusShifting, "delta+-SPH particle shifting (Sun et al. 2017)",
          prepasses=("surface_and_shifting_terms",), needs_free_surface=True),
    Entry("shifting", "ipst", P.IteratedShifting, "iterated particle shifting (after Huang et al. 2019)",
          prepasses=("surface_and_shifting_terms",), needs_free_surface=True,
          options={"iterations": "shift_iterations", "tolerance": "shift_tolerance", "every": "shift_every",
                   "taylor_order": "shift_taylor_order"}),
], optional=True)

walls = Kind("walls", [
    Entry("walls", kind, _walls.MirrorWalls, f"mirror-ghost walls, {kind}", needs_walls=True)
    for kind in _walls.MirrorWalls.kinds], optional=False)

integrators = Kind("integrator", [
    Entry("integrator", i.name, i, (i.__doc__ or "").strip().splitlines()[0])
    for i in _integrators.INTEGRATORS.values()], optional=False)

KINDS: Mapping[str, Kind] = MappingProxyType({k.kind: k for k in (
    kernels, schemes, viscosities, diffusions, shiftings, walls, integrators)})


def choices(kind: str) -> tuple:
    """The names the command line accepts for ``kind`` (``"none"`` first where optional)."""
    return KINDS[kind].choices()


def entry(kind: str, name: str) -> Entry:
    return KINDS[kind][name]


def entry_of(component) -> Entry:
    """The entry of a component object (the most derived registered class wins)."""
    for kind in KINDS.values():
        for e in kind.values():
            if e.component is not None and component is e.component:
                return e
    for kind in KINDS.values():
        for e in kind.values():
            if e.component is None and type(component) is e.cls:
                if kind is walls:
                    return kind[component.kind]
                return e
    raise ValueError(f"no registered component of type {type(component).__name__}")


def is_physical_viscosity(name: str) -> bool:
    """Whether ``--viscosity name`` is a material viscosity (``"none"``: False)."""
    return name != "none" and viscosities[name].is_physical_viscosity
