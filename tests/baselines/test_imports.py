"""The import graph of baselines/ and train/: baselines never imports train; no cycles."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("baselines", "train")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (at any level, function bodies included)."""
    mods = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                if name in mods and name != mod:
                    graph[mod].add(name)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state, stack = [], {}, []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                found.append(stack[stack.index(n) :] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return found


def test_the_graph_sees_function_level_imports():
    g = import_graph()
    assert "baselines.agents" in g["baselines.policies"]  # imported inside policy_names
    assert "baselines.benchmark" in g["baselines.cli"]  # imported inside cmd_benchmark


def test_baselines_never_imports_train():
    g = import_graph()
    bad = {
        m: sorted(d for d in deps if d.split(".")[0] == "train") for m, deps in g.items() if m.startswith("baselines")
    }
    assert not {m: d for m, d in bad.items() if d}


def test_no_import_cycles():
    # a submodule importing its own package's __init__ is how Python packages work, not a cycle
    g = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in import_graph().items()}
    assert _cycles(g) == []


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"a"}}) == [["a", "b", "a"]]
