"""The layers of DESIGN.md: no import cycle inside ``src/ofmpc``.

The graph is read from the source with ``ast``: every ``import`` / ``from ... import`` of
an ofmpc module, at module level or inside a function (a lazy import closes a cycle at
run time all the same); imports under ``if TYPE_CHECKING:`` are left out (they never
run).  ``from . import x`` counts as an edge to the module ``x`` when it is one, else to
the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import ofmpc

ROOT = Path(ofmpc.__file__).resolve().parent


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if package else parts)] = (path, package)
    return out


def _targets(module: str, package: bool, node: ast.AST, known: dict) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "ofmpc"]
    assert isinstance(node, ast.ImportFrom)
    if node.level:
        base = module.split(".") if package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join(base + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if target.split(".")[0] != "ofmpc":
        return []
    return [f"{target}.{a.name}" if f"{target}.{a.name}" in known else target
            for a in node.names]


def import_graph() -> dict[str, set[str]]:
    """``{module: modules it imports}`` over the ofmpc package."""
    known = _modules()
    graph: dict[str, set[str]] = {m: set() for m in known}
    for module, (path, package) in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        typing_only = {
            id(inner)
            for node in ast.walk(tree)
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for inner in ast.walk(node)
        }
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in typing_only:
                graph[module] |= {t for t in _targets(module, package, node, known)
                                  if t in known and t != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_lazy_imports_and_skips_typing_only_ones():
    graph = import_graph()
    assert "ofmpc.diagnostics" in graph["ofmpc.controller"]  # MPC.review's lazy import
    assert "ofmpc.controller" not in graph["ofmpc.lti"]  # only under TYPE_CHECKING
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("layer", ["ofmpc.diagnostics", "ofmpc.plotting", "ofmpc.solvers",
                                   "ofmpc.bench"])
def test_layers_take_part_in_no_cycle(layer):
    for comp in cycles(import_graph()):
        inside = [m for m in comp if m == layer or m.startswith(layer + ".")]
        assert not inside, f"import cycle through {inside}: {comp}"


def test_diagnostics_never_import_the_controller():
    graph = import_graph()
    for module, deps in graph.items():
        if module.startswith("ofmpc.diagnostics"):
            assert not {"ofmpc.controller", "ofmpc.statespace_mpc"} & deps, module


def test_no_import_cycle_anywhere():
    assert cycles(import_graph()) == []
