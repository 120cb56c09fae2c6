"""The package's import graph: no cycles, and nothing heavy loaded by ``import jaxmorph``."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxmorph"


def _import_graph() -> dict[str, set[str]]:
    """Module -> the jaxmorph modules it imports (anywhere in the file, function bodies too)."""
    files = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        files[name] = path
    graph = {}
    for name, path in files.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in files}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:  # `from jaxmorph import tasks` is the module jaxmorph.tasks
                    full = f"{node.module}.{a.name}"
                    if full in files:
                        deps.add(full)
                    elif node.module in files:
                        deps.add(node.module)
        graph[name] = deps - {name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state, stack, found = {}, [], []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                found.append(stack[stack.index(v):] + [v])
            elif v not in state:
                visit(v)
        stack.pop()
        state[u] = 2

    for u in sorted(graph):
        if u not in state:
            visit(u)
    return found


def test_cycle_finder_finds_a_planted_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_has_no_cycle():
    graph = _import_graph()
    assert {"jaxmorph", "jaxmorph.methods.core", "jaxmorph.reward"} <= set(graph)
    assert _cycles(graph) == []


def test_import_jaxmorph_loads_no_method_module_optax_or_matplotlib():
    code = (
        "import sys, jaxmorph as jm\n"
        "heavy = ['optax', 'matplotlib', 'brax', 'mujoco'] + [f'jaxmorph.methods.{m}' for m in "
        "('sac', 'ddpg', 'ppo', 'cmaes', 'pso', 'bo', 'grid', 'gradient', 'random_search')]\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
        "print(len(jm.available()))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(PACKAGE.parent)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    loaded, n = out.stdout.split("\n")[:2]
    assert loaded == "[]"
    assert int(n) == 9
