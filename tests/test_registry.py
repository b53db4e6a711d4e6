"""``solver.registry``: one list of component names, their classes, slots and traits."""
import ast
from pathlib import Path

import pytest

from solver import registry
from solver.integrators import INTEGRATORS
from solver.kernels import KERNELS
from solver.physics import ALL_SCHEMES, Scheme

SOLVER = Path(registry.__file__).parent


def test_each_kind_lists_its_classes_names_once():
    assert tuple(registry.kernels) == tuple(KERNELS)
    assert tuple(registry.integrators) == tuple(INTEGRATORS)
    assert tuple(registry.schemes) == tuple(ALL_SCHEMES)
    for kind in registry.KINDS.values():
        for name, e in kind.items():
            assert e.name == name and e.kind == kind.kind
            obj = e.component if e.component is not None else e.cls
            # the class (or the scheme instance) carries the same name: no second spelling
            assert getattr(obj, "name", name) == name or kind is registry.walls, (kind.kind, name)
    assert registry.choices("viscosity")[0] == "none" and registry.choices("kernel")[0] != "none"


def test_physical_viscosity_trait_counts_the_corrected_laplacian():
    # the drift this registry removes: 'corrected' is a material viscosity like mg and morris
    physical = {n for n, e in registry.viscosities.items() if e.is_physical_viscosity}
    assert {"mg", "morris", "corrected"} <= physical
    assert "artificial" not in physical
    # central pair forces conserve angular momentum; Morris-type and the corrected scheme do not
    assert registry.viscosities["mg"].conserves_angular_momentum
    assert not registry.viscosities["morris"].conserves_angular_momentum
    assert registry.schemes["5"].conserves_angular_momentum and not registry.schemes["corrected"].conserves_angular_momentum
    assert registry.is_physical_viscosity("corrected") and not registry.is_physical_viscosity("none")


def test_unknown_name_is_refused_naming_kind_and_choices():
    with pytest.raises(ValueError, match=r"viscosity: unknown viscosity 'mgg'; accepted: none, mg, morris"):
        registry.entry("viscosity", "mgg")


def test_entry_of_finds_components():
    from solver.walls import MirrorWalls, Wall

    assert registry.entry_of(registry.viscosities["morris"].build(mu=0.1)).name == "morris"
    assert registry.entry_of(ALL_SCHEMES["4bis"]).name == "4bis"
    assert registry.entry_of(MirrorWalls((Wall(1, 0.0),), kind="no-slip")).name == "no-slip"
    assert isinstance(registry.schemes["5"].build(), Scheme)


def test_slot_calls_come_from_the_declared_signatures():
    e = registry.viscosities["mg"]
    assert e.signature("viscous_pair") == ("dux", "duy", "dx", "dy", "r2", "gx", "gy", "eta2", "dim_factor")
    assert registry.slot_call("viscous_pair", e.slots["viscous_pair"]) == \
        "viscous_pair(dux, duy, dx, dy, r2, gx, gy, eta2, dim_factor)"
    for kind in registry.KINDS.values():
        for e in kind.values():
            for binding in e.slots:
                assert set(e.signature(binding)) <= set(registry.SLOTS[binding].offers)


def test_a_pair_function_asking_for_what_the_loop_lacks_is_refused():
    def bad_pair(dux, duy, temperature_j):
        return dux, duy

    with pytest.raises(ValueError, match="viscous_pair: bad_pair asks for temperature_j"):
        registry.slot_call("viscous_pair", bad_pair)


def _string_constants(path):
    tree = ast.parse(path.read_text())
    allowed = set()
    for node in ast.walk(tree):  # a class's own ``name = "..."`` is where the name is defined
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id in ("name", "kind", "kinds") for t in targets):
                if node.value is not None:
                    allowed.update(id(c) for c in ast.walk(node.value) if isinstance(c, ast.Constant))
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Scheme" and node.args:
            allowed.add(id(node.args[0]))  # a scheme's definition names it
    return [(c.value, c.lineno) for c in ast.walk(tree)
            if isinstance(c, ast.Constant) and isinstance(c.value, str) and id(c) not in allowed]


# Modules not yet reading the registry (their wiring follows): see the closing note of this change.
NOT_YET_WIRED: set = set()


def test_no_solver_module_spells_a_component_name():
    names = {n for kind in (registry.kernels, registry.viscosities, registry.diffusions, registry.shiftings,
                            registry.walls, registry.integrators) for n in kind}
    found = []
    for path in sorted(SOLVER.glob("*.py")):
        if path.name in NOT_YET_WIRED or path.name == "registry.py":
            continue
        found += [(path.name, line, s) for s, line in _string_constants(path) if s in names]
    assert not found, found


def test_generated_neighbour_loop_means_what_the_template_says():
    """``solver.pairloop`` expands ``for j, dx, dy, r2 in pairs_within_support(...)`` into an
    inline loop: the compiled generated ``kernel_sums`` and ``renormalised_gradient`` equal the
    template's own functions run as plain Python (the generator's pure-Python meaning of the
    loop) to round-off (1e-13; the same sums in the same order, compiled vs interpreted)."""
    import numpy as np

    from solver import rhs_template
    from solver.kernels import WendlandC2
    from solver.neighbours import Box, neighbour_list
    from solver.params import pair_parameters
    from solver.specialise import specialise

    rng = np.random.default_rng(2)
    pos = rng.uniform(0.0, 1.0, (120, 2))
    kernel = WendlandC2()
    h = 0.12
    box = Box((0.0, 0.0), (1.0, 1.0), (True, True))
    nbr, count = neighbour_list(pos, kernel.radius(h), box, 64)
    par = pair_parameters(kernel, h)
    lengths = box.periodic_lengths()
    vol = rng.uniform(0.5, 1.5, 120) / 120
    field = np.sin(3 * pos[:, 0]) + pos[:, 1] ** 2
    generated = specialise("solver.rhs_template", {})
    for name, args, out in (("kernel_sums", (pos, vol, nbr, count, lengths, par, 120), np.empty(120)),
                            ("renormalised_gradient", (pos, field, vol, nbr, count, lengths, par, 120),
                             np.empty((120, 2)))):
        compiled, plain = out.copy(), out.copy()
        getattr(generated, name)(*args, compiled)
        getattr(rhs_template, name).py_func(*args, plain)
        np.testing.assert_allclose(compiled, plain, rtol=0, atol=1e-13 * np.abs(plain).max())
        assert np.abs(plain).max() > 0


def test_pair_loop_generator_refuses_a_malformed_neighbour_loop():
    from solver import pairloop

    with pytest.raises(ValueError, match="pairs_within_support takes 6 arguments and yields 4 values"):
        pairloop.expand("def f(i):\n    for j, dx in pairs_within_support(i, pos):\n        pass\n", {})
    with pytest.raises(ValueError, match="body_of\\(missing\\): no such function"):
        pairloop.expand("def f(i):\n    body_of(missing)\n", {})


def _dispatches_on_a_name(tree, names):
    """Where a module *dispatches on* or *lists* component names: a comparison with one
    (``viscosity in ("mg", "morris")``), a dict key, a subscript by one, or a literal tuple/list/
    set of two or more. A single name used as a value (an option's default, a benchmark's chosen
    configuration) selects a configuration; it is no copy of the registry and may drift nowhere."""
    def is_name(n):
        return isinstance(n, ast.Constant) and isinstance(n.value, str) and n.value in names

    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            out.update((x.lineno, x.value) for c in (node.left, *node.comparators) for x in ast.walk(c) if is_name(x))
        elif isinstance(node, ast.Dict):
            out.update((k.lineno, k.value) for k in node.keys if k is not None and is_name(k))
        elif isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            listed = [e for e in node.elts if is_name(e)]
            if len(listed) >= 2:
                out.update((e.lineno, e.value) for e in listed)
        elif isinstance(node, ast.Subscript) and is_name(node.slice):
            out.add((node.slice.lineno, node.slice.value))
    return sorted(out)


# sphverify modules allowed to name components in a comparison, key or list, and why
# (CLI choices, validation, cost estimates, runner and cases read the registry)
SPHVERIFY_NAME_EXCEPTIONS = {
    # its claims select the study's rows by viscosity/kernel; rebuilt by another change (known)
    "consistency/claims.py": "claims select the study's rows by name",
    # MG and Morris have a fused closed-form operator loop there; every other viscosity goes
    # through its registry pair function (operators.viscous_operator_arrays)
    "consistency/operators.py": "the fused MG/Morris operator loop",
    "consistency/study.py": "MG's lattice dissipation limit has its own formula (r.E.r term)",
    "consistency/sets.py": "OPERATORS: each study row's continuum limit (the claim's theory)",
    # benchmarks time chosen configurations against each other (the ratio is the figure)
    "bench/goals.py": "the diffusion-cost ratio times antuono against antuono-lagged",
    "stability.py": "the quick stability sweep's chosen integrators",
}


def test_no_sphverify_module_dispatches_on_a_component_name():
    names = {n for kind in (registry.kernels, registry.viscosities, registry.diffusions, registry.shiftings,
                            registry.walls, registry.integrators) for n in kind}
    root = SOLVER.parent / "sphverify"
    found, excepted = [], set()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        hits = _dispatches_on_a_name(ast.parse(path.read_text()), names)
        if rel in SPHVERIFY_NAME_EXCEPTIONS:
            if hits:
                excepted.add(rel)
            continue
        found += [(rel, line, s) for line, s in hits]
    assert not found, found
    # an exception nothing needs any more is removed, not kept
    assert excepted == set(SPHVERIFY_NAME_EXCEPTIONS), set(SPHVERIFY_NAME_EXCEPTIONS) - excepted


def test_cli_lists_every_registered_viscosity():
    from sphverify.config import RUN_OPTION_BY_NAME

    assert RUN_OPTION_BY_NAME["viscosity"].choices == registry.choices("viscosity")
    assert "espanol-revenga" in RUN_OPTION_BY_NAME["viscosity"].choices
