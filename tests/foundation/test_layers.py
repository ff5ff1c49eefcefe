"""The rooms of src/flowahead import only downwards (docs/architecture.md, "Rooms")."""

from __future__ import annotations

import ast
from collections import defaultdict
from functools import cache
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "flowahead"
FOUNDATION = {"errors", "files", "grid", "camera", "progress", "parallel", "__init__"}
ALLOWED = {
    "errors": set(),
    "files": {"errors"},
    "grid": {"errors"},
    "camera": {"errors"},
    "progress": set(),
    "parallel": {"errors", "progress"},
    "mixture": {"errors", "files"},
    "vision": FOUNDATION,
    "io": FOUNDATION,
    "sim": FOUNDATION | {"io"},
    "anticipation": FOUNDATION | {"mixture", "io"},
    "evaluation": FOUNDATION | {"mixture", "io", "vision", "sim", "anticipation"},
    "live": FOUNDATION | {"mixture", "io", "vision", "sim", "anticipation", "evaluation"},
    "commands": FOUNDATION
    | {"mixture", "io", "vision", "sim", "anticipation", "evaluation", "live"},
    "cli": FOUNDATION | {"commands"},
    "__main__": {"cli"},
}


@cache
def _imports() -> dict[str, dict[str, set[str]]]:
    """room -> imported room -> files that import it (parsed once for every room's test)."""
    found: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC)
        room = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                parts = name.split(".")
                if parts[0] == "flowahead":
                    target = parts[1] if len(parts) > 1 else "__init__"
                    if target != room:
                        found[room][target].add(str(rel))
    return found


@pytest.mark.parametrize("room", sorted(ALLOWED))
def test_each_room_imports_only_the_rooms_below_it(room):
    bad = {t: sorted(files) for t, files in _imports()[room].items() if t not in ALLOWED[room]}
    assert bad == {}, f"{room} imports {bad}"


def test_every_room_is_listed():
    rooms = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    rooms |= {p.stem for p in SRC.glob("*.py")}
    assert rooms - {"__init__"} <= set(ALLOWED)


def _module_graph() -> dict[str, set[str]]:
    """Module -> flowahead modules it imports at module level (lazy imports inside
    functions and TYPE_CHECKING blocks excluded: they run after both modules exist)."""
    modules = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                subs = {f"{node.module}.{a.name}" for a in node.names} & modules.keys()
                deps |= subs or {node.module}  # `from pkg import submodule` needs only it
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def test_no_import_circle():
    graph = _module_graph()
    state: dict[str, int] = {}
    circles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                circles.append([*path[path.index(dep) :], dep])
            elif dep not in state:
                visit(dep, [*path, dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert circles == []
