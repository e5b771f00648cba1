"""The package's import graph (read from the code with ast): no circle, and no import from a lower
layer to a higher one (docs/design.md, "The code's layers")."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "uav_torchrl"
# lowest first; a module imports only from its own layer or below (within a layer: no circle)
LAYERS = [
    {"physics", "world", "plugins", "jsonio", "checkpoint"},
    {"envs"},
    {"models", "objectives", "baselines", "search"},
    {"policies", "evaluation", "cli"},
    {"algorithms"},
    {"training"},
    {"figures", "ddpg", "bench"},
]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every uav_torchrl module that ``path`` imports, at module level or inside functions."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("uav_torchrl"):
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)  # `from pkg import module`
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("uav_torchrl"))
    return out


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {m: {i for i in imports(p) if i in modules and i != m} for m, p in modules.items()}


def layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else "__init__"
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"{module}: in no layer of tests/test_layering.py")


def test_every_module_has_a_layer_and_imports_only_downwards():
    upward = [f"{m} -> {i}" for m, deps in graph().items() if m != "uav_torchrl" for i in deps
              if i != "uav_torchrl" and layer(i) > layer(m)]
    assert upward == []


def find_circles(edges: dict[str, set[str]]) -> list[str]:
    """Every back edge of a depth-first search, as the circle it closes ("a -> b -> a")."""
    state: dict[str, int] = {}
    circles: list[str] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for i in sorted(edges.get(m, ())):
            if state.get(i) == 1:
                circles.append(" -> ".join(path[path.index(i):] + [i]))
            elif i not in state:
                visit(i, [*path, i])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    return circles


def test_the_import_graph_has_no_circle():
    g = graph()
    # a package's __init__ that re-exports its own modules is not a circle of the code
    edges = {m: {i for i in deps if not (m.startswith(i + ".") and g.get(i))} for m, deps in g.items()}
    assert find_circles(edges) == []


def test_the_checks_catch_hand_made_cases():
    """The checks themselves: a circle of three modules, and upward imports by layer."""
    assert find_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a -> b -> c -> a"]
    assert find_circles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []
    assert layer("uav_torchrl.baselines.common") > layer("uav_torchrl.envs.goals")
    assert layer("uav_torchrl.training.runner") > layer("uav_torchrl.algorithms.dqn") > layer("uav_torchrl.policies")
