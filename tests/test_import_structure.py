"""The package's import structure: no circle between modules, and no module imports from a
layer above its own.

Every import statement counts, the ones inside functions included: a deferred import still
ties two modules together, it only hides a circle until the function runs. Only imports under
``if TYPE_CHECKING:`` are left out (annotations; never executed), except in a package
``__init__`` that calls :func:`forte_torch._lazy.lazy_exports`: there that block is the lazy
export table, and its module paths count as the package's imports (reading the name runs
that import). A package's ``__init__`` is a module of its own. Importing ``a.b.c`` is an edge to ``a.b.c`` only, not to ``a.b``'s ``__init__`` (the
package ``__init__`` modules re-export lazily, so they import nothing on that path).
``importlib.import_module`` of a computed name (the registry's discovery of the built-in
families, the CLI's subcommand table) is no edge: that is the plugin mechanism by design.

Run with ``-s`` to print the layer table and how many modules and edges were checked.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from functools import lru_cache
from itertools import pairwise
from pathlib import Path

PACKAGE = "forte_torch"
PKG_DIR = Path(__file__).resolve().parents[1] / PACKAGE

#: The layers, bottom to top. A module may import modules of its own layer or of a layer
#: below, never of one above. An entry names a module or a subpackage (then every module
#: under it); the package itself (its ``__init__``, the notebook facade that re-exports
#: every layer) matches by its exact name only, so a new top-level module must be placed
#: here by hand.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("core", ("forte_torch.exceptions", "forte_torch.types", "forte_torch._lazy", "forte_torch._paths",
              "forte_torch._procs", "forte_torch._registry", "forte_torch._safe_io",
              "forte_torch._tensor")),
    ("spd", ("forte_torch.spd",)),
    ("estimation", ("forte_torch.estimation",)),
    ("kinematics", ("forte_torch.kinematics",)),
    ("planning", ("forte_torch.planning",)),
    ("control", ("forte_torch.control",)),
    ("sim", ("forte_torch.sim",)),
    ("tasks", ("forte_torch.tasks",)),
    ("runner", ("forte_torch.runner",)),
    ("extras", ("forte_torch.tuning",)),
    ("cli", ("forte_torch.cli",)),
    ("api", ("forte_torch", "forte_torch.__main__")),
)

Edge = tuple[str, str, int]  # (importer, imported, line)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG_DIR.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@lru_cache(maxsize=1)
def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG_DIR.rglob("*.py"))}


def layer_of(module: str) -> int | None:
    """Index into :data:`LAYERS` of ``module`` (None: no layer names it)."""
    for i, (_, entries) in enumerate(LAYERS):
        for entry in entries:
            if module == entry or (entry != PACKAGE and module.startswith(entry + ".")):
                return i
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _import_nodes(node: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import under ``node``, at any depth, except the bodies of ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.orelse:
                yield from _import_nodes(ast.Module(body=[stmt], type_ignores=[]))
            continue
        if isinstance(child, ast.Import | ast.ImportFrom):
            yield child
        yield from _import_nodes(child)


def _absolute(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if _modules()[module].name != "__init__.py":
        base.pop()
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _lazy_targets(tree: ast.Module) -> Iterator[tuple[str, int]]:
    """The export table of a module that calls ``lazy_exports``: the modules its top-level
    ``if TYPE_CHECKING:`` block imports from (what ``lazy_exports(__name__, __file__)``
    resolves at run time), and package module paths (``"forte_torch.…"`` strings) in its
    module-level dict literals (an explicit table)."""
    calls = any(isinstance(n, ast.Call) and getattr(n.func, "id", None) == "lazy_exports"
                for n in ast.walk(tree))
    if not calls:
        return
    for stmt in tree.body:
        if isinstance(stmt, ast.If) and _is_type_checking(stmt.test):
            for imp in stmt.body:
                if isinstance(imp, ast.ImportFrom) and imp.module and imp.module.startswith(PACKAGE + "."):
                    yield imp.module, imp.lineno
    for stmt in tree.body:
        value = stmt.value if isinstance(stmt, ast.Assign | ast.AnnAssign) else None
        if value is None:
            continue
        for n in ast.walk(value):
            if isinstance(n, ast.Dict):
                for v in n.values:
                    if isinstance(v, ast.Constant) and isinstance(v.value, str) \
                            and v.value.startswith(PACKAGE + "."):
                        yield v.value, v.lineno


def _imported(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The dotted names ``node`` imports from the package (``from a import b``: ``a.b`` when
    that is a module, else ``a``), as written: a name that is no module of the package is a
    broken import, reported by :func:`test_every_imported_module_exists` and no edge."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == PACKAGE]
    base = _absolute(module, node)
    if base.split(".")[0] != PACKAGE:
        return []
    return [f"{base}.{a.name}" if f"{base}.{a.name}" in _modules() else base for a in node.names]


def _edges_of(module: str) -> list[Edge]:
    tree = ast.parse(_modules()[module].read_text(encoding="utf-8"))
    out: list[Edge] = []
    for node in _import_nodes(tree):
        out += [(module, t, node.lineno) for t in _imported(module, node) if t in _modules() and t != module]
    out += [(module, t, line) for t, line in _lazy_targets(tree) if t in _modules() and t != module]
    return list(dict.fromkeys(out))  # one edge per import site, in order


@lru_cache(maxsize=1)
def import_graph() -> tuple[Edge, ...]:
    """Every import edge between two modules of the package (one per import site)."""
    return tuple(e for m in _modules() for e in _edges_of(m))


def _adjacency() -> dict[str, list[str]]:
    adj: dict[str, list[str]] = {m: [] for m in _modules()}
    for a, b, _ in import_graph():
        if b not in adj[a]:
            adj[a].append(b)
    return adj


def find_circles(adj: dict[str, list[str]]) -> list[list[str]]:
    """The circles of the graph, each as a chain ``[m0, m1, ..., m0]``: in every strongly
    connected component of more than one module (Tarjan's algorithm, iterative), a shortest
    circle through each of its modules, each circle once."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    for root in sorted(adj):
        if root in index:
            continue
        work = [(root, iter(sorted(adj[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(adj[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    components.append(sorted(comp))
    circles: dict[frozenset[tuple[str, str]], list[str]] = {}
    for comp in components:
        for start in comp:
            chain = _circle_through(start, set(comp), adj)
            circles.setdefault(frozenset(pairwise(chain)), chain)
    return list(circles.values())


def _circle_through(start: str, members: set[str], adj: dict[str, list[str]]) -> list[str]:
    """A shortest circle through ``start`` inside its component ``members`` (breadth-first)."""
    parent: dict[str, str] = {}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in adj[v]:
                if w == start:
                    chain = [v]
                    while chain[-1] != start:
                        chain.append(parent[chain[-1]])
                    return [start, *reversed(chain[:-1]), start]
                if w in members and w not in parent and w != start:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no circle through {start}")  # pragma: no cover


def _layer_table() -> str:
    counts = [sum(layer_of(m) == i for m in _modules()) for i in range(len(LAYERS))]
    rows = [f"{i:>2}  {name:<10}  {n:>3} modules  {', '.join(entries)}"
            for i, ((name, entries), n) in enumerate(zip(LAYERS, counts, strict=True))]
    return "layers, bottom to top:\n" + "\n".join(rows)


def test_every_module_has_a_layer():
    missing = [m for m in _modules() if layer_of(m) is None]
    assert missing == [], f"modules no layer names (add them to LAYERS): {missing}"


def test_every_imported_module_exists():
    """An import (or a lazy export) of a module the package does not have, left behind by a
    move, is no edge of the graph, so the checks below cannot see it: it is reported here."""
    missing = []
    for m, path in _modules().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        missing += [f"  {m}:{node.lineno} imports {name}" for node in _import_nodes(tree)
                    for name in _imported(m, node) if name not in _modules()]
        missing += [f"  {m}:{line} lazily exports from {name}" for name, line in _lazy_targets(tree)
                    if name not in _modules()]
    assert missing == [], "imports of modules that do not exist:\n" + "\n".join(missing)


def test_no_import_circle():
    circles = find_circles(_adjacency())
    chains = "\n".join("  " + " -> ".join(c) for c in circles)
    assert circles == [], f"{len(circles)} import circle(s):\n{chains}"


def test_no_module_imports_from_a_layer_above():
    edges = import_graph()
    print()
    print(_layer_table())
    print(f"checked {len(_modules())} modules, {len(edges)} import edges "
          f"({len({(a, b) for a, b, _ in edges})} distinct module pairs)")
    upward = []
    for a, b, line in edges:
        la, lb = layer_of(a), layer_of(b)
        if la is not None and lb is not None and lb > la:
            upward.append(f"  {a}:{line} ({LAYERS[la][0]}) imports {b} ({LAYERS[lb][0]})")
    assert upward == [], "imports from a layer above:\n" + "\n".join(upward)


def test_the_checker_sees_deferred_imports_and_circles():
    """The graph builder itself: a function-level import is an edge, a TYPE_CHECKING one is
    not, and a circle of three is reported as its chain."""
    src = ("from typing import TYPE_CHECKING\n"
           "if TYPE_CHECKING:\n    from forte_torch.sim import plant\n"
           "def f():\n    from forte_torch.control import mppi\n")
    names = [n.module for n in _import_nodes(ast.parse(src)) if isinstance(n, ast.ImportFrom)]
    assert names == ["typing", "forte_torch.control"]
    adj = {"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}
    assert find_circles(adj) == [["a", "b", "c", "a"]]
    assert find_circles({"a": ["b"], "b": []}) == []
