"""The package's layers point down: an AST scan of every ``import`` in sphverify/ (at module top
and inside functions) against the layer map below, and no import cycle among its modules.

A module may import its own layer or lower ones. ``solver`` is below all of them (it never
imports sphverify; tests/test_registry.py and the solver's own docs keep that).
"""
import ast
from collections import defaultdict
from pathlib import Path

import sphverify

ROOT = Path(sphverify.__file__).parent

# (layer, module-name prefixes), bottom first; a module takes the layer of its longest prefix
LAYERS = (
    # options, results layout, files, provenance, units, reference solutions, numerics
    ("base", ("sphverify", "sphverify.config", "sphverify.units", "sphverify.cf", "sphverify.io",
              "sphverify.integrity", "sphverify.ownership", "sphverify.provenance", "sphverify.results",
              "sphverify.progress", "sphverify.startup", "sphverify.frontier", "sphverify.references",
              "sphverify.claims")),
    # what a case is (the protocol the driver runs)
    ("case protocol", ("sphverify.cases.base",)),
    # the cost of a run, from a probe of the case's setup, checked before any work
    ("cost", ("sphverify.cost",)),
    # solver drivers: one run of a case, another code's particles read, PySPH installed
    ("drivers", ("sphverify.runner", "sphverify.external.format", "sphverify.external.pysph_env")),
    # the cases, and the run options parsed for them
    ("cases", ("sphverify.cases", "sphverify.runargs")),
    # studies and analysis: sweeps, convergence, checks, verdicts, consistency, stability, scoring
    ("analysis", ("sphverify.sweep", "sphverify.convergence", "sphverify.check", "sphverify.verdicts",
                  "sphverify.consistency", "sphverify.stability", "sphverify.external")),
    ("report", ("sphverify.report",)),
    ("commands", ("sphverify.cli",)),
    ("benchmarks", ("sphverify.bench",)),
)

# Upward imports not yet removed, each with its reason. (importer, imported): reason
KNOWN_UPWARD = {
    # not finished here: each case still draws its own report figure (``report_figure``, a lazy
    # import of the report's figure helpers); cases are to return figure data, the report to draw
    **{(f"sphverify.cases.{c}", "sphverify.report.figures"): "the case draws its figure (to become figure data)"
       for c in ("hydrostatic", "oscillating_drop", "standing_wave", "taylor_green")},
}


def _module_name(path: Path) -> str:
    parts = ("sphverify", *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in ROOT.rglob("*.py")}


def layer_of(module: str) -> int:
    best = max((p for _, prefixes in LAYERS for p in prefixes if module == p or module.startswith(p + ".")),
               key=len)
    return next(i for i, (_, prefixes) in enumerate(LAYERS) if best in prefixes)


def _imports(module: str, path: Path):
    """(imported sphverify module, line) for every import statement of ``module``."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for a in node.names:
                sub = f"{target}.{a.name}"
                yield (sub if sub in MODULES else target), node.lineno


def _graph():
    edges = defaultdict(dict)
    for module, path in MODULES.items():
        for target, line in _imports(module, path):
            if target in MODULES and target != module and not module.startswith(target + "."):
                edges[module].setdefault(target, line)  # a package's __init__ is no cycle with its own modules
    return edges


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


def test_no_import_goes_up_a_layer():
    up = []
    for module, targets in _graph().items():
        for target, line in targets.items():
            if layer_of(target) > layer_of(module) and (module, target) not in KNOWN_UPWARD:
                up.append(f"{module} (l.{line}, {LAYERS[layer_of(module)][0]}) -> {target} "
                          f"({LAYERS[layer_of(target)][0]})")
    assert not up, "\n".join(sorted(up))


def test_known_upward_imports_still_exist():
    # a known exception that no longer happens is removed from the list
    graph = _graph()
    gone = [k for k in KNOWN_UPWARD if k[1] not in graph.get(k[0], {})]
    assert not gone, gone


def test_no_import_cycle():
    graph = _graph()
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(MODULES):
        if v not in index:
            visit(v)
    assert not cycles, cycles
