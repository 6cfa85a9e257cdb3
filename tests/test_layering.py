"""The import layering of docs/ARCHITECTURE.md holds: every module imports only its own layer and those above it.

The layer order is read from the table in docs/ARCHITECTURE.md (so the document and the code cannot drift
apart); every import of every module under ``morphsym/`` is found with ``ast`` (module level, inside
functions, and ``importlib.import_module`` / ``__import__`` with a constant name).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "morphsym"


def layer_order() -> list[str]:
    """The layers of the ARCHITECTURE.md table, top (imports nothing above) to bottom."""
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
    layers = re.findall(r"^\| `morphsym\.([\w.]+)` \|", text, flags=re.M)
    assert layers, "docs/ARCHITECTURE.md lost its layer table"
    return layers


def layer_of(module: str, order: list[str] | None = None) -> str | None:
    """'morphsym.nn.basis' -> 'nn'; the package root -> None; ``__main__`` is part of the cli layer.

    A row of the table may name a single module (``morphsym.cli.args``): that module is its own layer (the
    longest listed prefix wins), placed where the table puts it.
    """
    parts = module.split(".")
    if parts == ["morphsym"]:
        return None
    if parts[1] == "__main__":
        return "cli"
    for k in range(len(parts), 2, -1):
        if order is not None and ".".join(parts[1:k]) in order:
            return ".".join(parts[1:k])
    return parts[1]


def module_name(path: Path) -> tuple[str, bool]:
    """Dotted name of a source file and whether it is a package ``__init__``."""
    rel = path.relative_to(ROOT).with_suffix("").parts
    if rel[-1] == "__init__":
        return ".".join(rel[:-1]), True
    return ".".join(rel), False


def imported_modules(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every morphsym import in ``source`` (relative imports resolved)."""
    package = module.split(".") if is_package else module.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                if node.module:
                    out.append((node.lineno, ".".join(base + [node.module])))
                else:  # from .. import io  ->  morphsym.io
                    out += [(node.lineno, ".".join(base + [a.name])) for a in node.names]
            elif node.module == "morphsym":  # from morphsym import observables
                out += [(node.lineno, f"morphsym.{a.name}") for a in node.names if a.name != "__version__"]
            else:
                out.append((node.lineno, node.module))
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant):
                target = str(node.args[0].value)
                if target.startswith("."):
                    dots = len(target) - len(target.lstrip("."))
                    target = ".".join(package[:len(package) - dots + 1] + [target.lstrip(".")])
                out.append((node.lineno, target))
    return [(line, m) for line, m in out if m == "morphsym" or m.startswith("morphsym.")]


def _source_of(module: str) -> Path | None:
    """The source file of a morphsym module, or None."""
    base = ROOT.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


#: modules the package root's ``__getattr__`` imports on first access of a facade name (never at ``import morphsym``:
#: test_import_morphsym_imports_nothing_else checks that)
ROOT_FACADE = {"morphsym.robots.spec"}


def violations(source: str, module: str, is_package: bool, order: list[str]) -> list[str]:
    rank = {name: k for k, name in enumerate(order)}
    own = layer_of(module, order)
    found = []
    for line, target in imported_modules(source, module, is_package):
        dep = layer_of(target, order)
        if own is None:  # the root imports only leaves, and its lazy facade (``morphsym.load_symmetry``)
            leaf = _source_of(target)
            if target in ROOT_FACADE:
                continue
            if leaf is None or imported_modules(leaf.read_text(), target, leaf.name == "__init__.py"):
                found.append(f"{module}:{line} imports {target}, which is not a module importing nothing of "
                             "morphsym (the package root imports only such leaves)")
        elif dep is None:
            continue  # the package root (``__version__``)
        elif dep not in rank:
            found.append(f"{module}:{line} imports {target}, whose layer {dep!r} is not in the table")
        elif rank[dep] > rank[own]:
            found.append(f"{module}:{line} ({own}) imports {target} ({dep}, a layer listed after it)")
    return found


def test_every_module_belongs_to_a_listed_layer():
    order = layer_order()
    unlisted = sorted({layer_of(module_name(p)[0], order) for p in PACKAGE.rglob("*.py")} - set(order) - {None})
    assert not unlisted, f"modules outside the layer table of docs/ARCHITECTURE.md: {unlisted}"


def test_layers_import_only_layers_above_them():
    order = layer_order()
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module, is_package = module_name(path)
        found += violations(path.read_text(), module, is_package, order)
    assert not found, "layering violations:\n" + "\n".join(found)


def test_the_layer_table_orders_the_core_as_documented():
    """groups -> reps -> irreps, nn, robots -> observables -> experiments, viz, rl -> cli (HELPER_RULES)."""
    rank = {name: k for k, name in enumerate(layer_order())}
    chain = [["groups"], ["reps"], ["irreps", "nn", "robots"], ["observables"], ["experiments", "viz", "rl"],
             ["cli"]]
    for upper, lower in zip(chain, chain[1:]):
        assert max(rank[a] for a in upper) < min(rank[b] for b in lower), (upper, lower)


@pytest.mark.parametrize("source, module, is_package, expected", [
    ("from morphsym.observables import observation", "morphsym.robots.robot", False, "morphsym.observables"),
    ("def f():\n    from ..observables import spec", "morphsym.robots.robot", False, "morphsym.observables"),
    ("from .. import observables", "morphsym.robots.robot", False, "morphsym.observables"),
    ("from morphsym import observables", "morphsym.robots.robot", False, "morphsym.observables"),
    ("import importlib\nimportlib.import_module('morphsym.observables')", "morphsym.robots", True,
     "morphsym.observables"),
    ("from ..cli import main", "morphsym.nn.linear", False, "morphsym.cli"),
])
def test_the_checker_sees_upward_imports_in_every_form(source, module, is_package, expected):
    """The checker itself: each form of an upward import is found and reported."""
    assert expected in [m for _, m in imported_modules(source, module, is_package)]
    assert violations(source, module, is_package, layer_order())


def test_a_module_row_is_its_own_layer():
    order = ["groups", "cli.args", "bench", "cli"]
    assert layer_of("morphsym.cli.args", order) == "cli.args" and layer_of("morphsym.cli.main", order) == "cli"
    assert violations("from ..cli.args import add_device_argument", "morphsym.bench.layers", False, order) == []
    assert violations("from ..cli.main import main", "morphsym.bench.layers", False, order)
    assert violations("from ..bench import layers", "morphsym.cli.args", False, order)


def test_the_package_root_imports_only_leaf_modules():
    order = layer_order()
    assert violations("from .workers import configure_openmp", "morphsym", True, order) == []  # stdlib only
    assert violations("from .robots import load_robot", "morphsym", True, order)
    assert violations("from .robots.spec import load_symmetry", "morphsym", True, order) == []  # the facade


@pytest.mark.light
def test_import_morphsym_imports_nothing_else_and_sets_nothing():
    """``import morphsym`` loads no other module of morphsym, no extra, not even torch, and leaves the environment
    as it was; ``morphsym.load_symmetry`` resolves on first access."""
    import json
    import subprocess
    import sys

    code = ("import os, sys, json; env = dict(os.environ); import morphsym; "
            "print(json.dumps([sorted(m for m in sys.modules if m.startswith('morphsym') or m.split('.')[0] in "
            "('torch', 'numpy', 'pinocchio', 'mujoco', 'matplotlib')), dict(os.environ) == env, "
            "callable(morphsym.load_symmetry)]))")
    mods, same_env, facade = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                                       check=True, timeout=120).stdout)
    assert mods == ["morphsym"] and same_env and facade


def test_the_checker_accepts_downward_and_same_layer_imports():
    src = "from ..reps import Rep\nfrom .basis import orbit_basis\nfrom morphsym import __version__\nimport numpy"
    assert violations(src, "morphsym.nn.linear", False, layer_order()) == []


def test_robot_observation_is_installed_by_observables():
    """The shorthand robot.observation(...) works once morphsym.observables is imported (which installs it)."""
    import morphsym.observables as obs
    from morphsym.robots import load_robot

    robot = load_robot("bolt")
    a, b = robot.observation(["q_js", "v_js"]), obs.observation(robot, ["q_js", "v_js"])
    assert a.dim == b.dim == robot.nq_j + robot.nv_j
    assert (a.rep.matrices() == b.rep.matrices()).all()


# ------------------------------------------------------------------ no import cycles
def package_sources(package: Path = PACKAGE) -> dict[str, tuple[str, bool]]:
    """module name -> (source, is_package) of every module under ``package``."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        module, is_package = module_name(path)
        out[module] = (path.read_text(), is_package)
    return out


def import_graph(sources: dict[str, tuple[str, bool]]) -> dict[str, dict[str, int]]:
    """module -> {morphsym module it imports: line of the first such import}.

    Every import counts (module level, inside functions, ``importlib.import_module``). A package is the node of its
    ``__init__``. An import names the longest prefix that is a module: ``from morphsym.robots.spec import X`` is
    an edge to ``morphsym.robots.spec``, ``from morphsym.robots import load_robot`` (or ``from . import X`` with X
    defined in the ``__init__``) one to the package ``morphsym.robots``. Importing a module of another package also
    runs that package's ``__init__`` first, so it is an edge to that package too; a module's own packages are
    already initialized when it runs, so no such edge to them (a package importing its own submodules to re-export
    them is no cycle, a submodule importing its package's ``__init__`` that imports it back is one).
    """
    def resolve(name: str) -> str | None:
        parts = name.split(".")
        while parts and ".".join(parts) not in sources:
            parts.pop()
        return ".".join(parts) or None

    graph: dict[str, dict[str, int]] = {}
    for module, (source, is_package) in sources.items():
        edges = graph.setdefault(module, {})
        own = module.split(".") if is_package else module.split(".")[:-1]
        for line, name in imported_modules(source, module, is_package):
            target = resolve(name)
            if target is None:
                continue
            parts = target.split(".")
            implied = [".".join(parts[:k]) for k in range(1, len(parts)) if own[:k] != parts[:k]]
            for dep in [target] + implied:
                if dep != module and dep in sources:
                    edges.setdefault(dep, line)
    return graph


def import_cycles(graph: dict[str, dict[str, int]]) -> list[tuple[list[str], list[str]]]:
    """The strongly connected components of more than one module (Tarjan), each as (a shortest cycle through its
    first module in sorted order, ``[a, b, ..., a]``; the component's modules, sorted)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while not comp or comp[-1] != v:
                comp.append(stack.pop())
            if len(comp) > 1:
                components.append(set(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for comp in components:  # a shortest cycle through the component's first module (breadth-first, inside it)
        start = min(comp)
        parent: dict[str, str] = {start: start}
        frontier, last = [start], None
        while last is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w == start and last is None:
                        last = v
                    elif w in comp and w not in parent:
                        parent[w] = v
                        nxt.append(w)
            frontier = nxt
        path = [start, last]
        while path[-1] != start:
            path.append(parent[path[-1]])
        cycles.append((path[::-1], sorted(comp)))
    return sorted(cycles)


def describe_cycle(cycle: list[str], component: list[str], graph: dict[str, dict[str, int]]) -> str:
    """``a:12 -> b:40 -> a``, each module with the line of its import of the next, and the component's size."""
    text = " -> ".join(f"{a}:{graph[a][b]}" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[-1]}"
    if len(component) > len(cycle) - 1:
        text += f" (one cycle of {len(component)} modules importing each other: {', '.join(component)})"
    return text


def test_no_module_import_cycles():
    """No module imports (directly or through others, at module level or lazily) a module that imports it: every
    subpackage is layered internally too (docs/ARCHITECTURE.md)."""
    graph = import_graph(package_sources())
    cycles = import_cycles(graph)
    assert not cycles, "import cycles (module:line of the import -> ...):\n" + "\n".join(
        describe_cycle(c, comp, graph) for c, comp in cycles)


def _cycles_of(modules: dict[str, tuple[str, bool]]) -> list[list[str]]:
    return [cycle for cycle, _ in import_cycles(import_graph(modules))]


def test_the_cycle_checker_sees_lazy_and_indirect_cycles():
    lazy = {"morphsym.a": ("from .b import f", False), "morphsym.b": ("def f():\n    from .c import g", False),
            "morphsym.c": ("import morphsym.a", False)}
    assert _cycles_of(lazy) == [["morphsym.a", "morphsym.b", "morphsym.c", "morphsym.a"]]
    chain = {"morphsym.a": ("from .b import f", False), "morphsym.b": ("from .c import g", False),
             "morphsym.c": ("import numpy", False)}
    assert _cycles_of(chain) == []


def test_the_cycle_checker_counts_a_package_init_as_its_module():
    pkg = {"morphsym.p": ("from .x import f\nfrom .y import g", True), "morphsym.p.x": ("from .y import g", False),
           "morphsym.p.y": ("import numpy", False)}
    assert _cycles_of(pkg) == []  # a package re-exporting its submodules
    up = dict(pkg, **{"morphsym.p.y": ("def g():\n    from . import f", False)})  # f: defined in p/__init__
    assert _cycles_of(up) == [["morphsym.p", "morphsym.p.y", "morphsym.p"]]
    up_abs = dict(pkg, **{"morphsym.p.y": ("from morphsym.p import f", False)})
    assert _cycles_of(up_abs) == [["morphsym.p", "morphsym.p.y", "morphsym.p"]]
    other = dict(pkg, **{"morphsym.q": ("from .p.x import f", False),  # importing p.x runs p/__init__ first
                         "morphsym.p.x": ("import numpy", False), "morphsym.p.y": ("from morphsym.q import h", False)})
    assert _cycles_of(other) == [["morphsym.p", "morphsym.p.y", "morphsym.q", "morphsym.p"]]
