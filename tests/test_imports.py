"""The package's import graph has no cycle, and the MAVLink layer knows no vehicle model.

The graph is built statically from the sources with ``ast``: every ``import`` and
``from ... import`` of a ``mavfdi`` module, at module level and inside functions
alike, and under ``if TYPE_CHECKING:`` too (an import moved into a function or behind a
flag still makes the two modules depend on each other; it only hides the cycle).  ``from pkg import name`` counts as
an import of ``pkg.name`` when that is a module, else of ``pkg``.  A module's
implicit import of its parent package is not counted (every submodule has it).
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "mavfdi"


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = ("mavfdi",) + p.relative_to(PKG).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _owner(name: str, mods: dict) -> str | None:
    """``name`` if it is a module of the package, else the nearest enclosing one."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def import_graph() -> dict[str, dict[str, list[int]]]:
    """module -> {imported module: [line numbers]} for every mavfdi import in it."""
    mods = _modules()
    graph: dict[str, dict[str, list[int]]] = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        deps: dict[str, list[int]] = {}
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod for a in node.names]
            for t in targets:
                if t == "mavfdi" or t.startswith("mavfdi."):
                    dep = _owner(t, mods)
                    if dep and dep != name:
                        deps.setdefault(dep, []).append(node.lineno)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, dict]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _describe(comp: list[str], graph: dict) -> str:
    inside = set(comp)
    edges = [f"{a} -> {b} (line {graph[a][b][0]})" for a in comp for b in sorted(graph[a]) if b in inside]
    return f"cycle of {len(comp)}: " + "; ".join(edges)


def test_the_import_graph_is_read_from_the_sources():
    g = import_graph()
    assert "mavfdi.monitor" in g and "mavfdi.mavlink.logfile" in g and "mavfdi.mavlink" in g
    assert "mavfdi.isolation" in g["mavfdi.monitor"]          # from .isolation import ...
    assert "mavfdi.mavlink.stream" in g["mavfdi.mavlink.logfile"]


def test_the_cycle_check_finds_a_cycle():
    g = {"a": {"b": [1]}, "b": {"c": [2]}, "c": {"a": [3]}, "d": {"a": [4]}}
    assert cycles(g) == [["a", "b", "c"]]
    assert cycles({"a": {"b": [1]}, "b": {}}) == []


def test_no_import_cycle_in_the_package():
    g = import_graph()
    found = cycles(g)
    assert not found, "\n".join(_describe(c, g) for c in found)


def test_the_mavlink_layer_imports_no_vehicle_model_nor_calibration():
    g = import_graph()
    bad = [f"{m} imports {d} (line {lines[0]})" for m, deps in g.items() if m.startswith("mavfdi.mavlink")
           for d, lines in deps.items()
           if d.startswith(("mavfdi.vehicle", "mavfdi.calibration"))]
    assert not bad, "\n".join(bad)
