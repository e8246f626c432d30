"""The package's layering: no import cycle among uavho's modules, and no import of uavho code
inside a function (which would hide one)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Repository folder -> package name of what the wheel installs from it.
PACKAGES = {"uavho": "uavho", "cli": "uavho.cli"}


def _modules() -> dict[str, Path]:
    mods = {}
    for folder, pkg in PACKAGES.items():
        for p in (ROOT / folder).rglob("*.py"):
            rel = p.relative_to(ROOT / folder).with_suffix("")
            parts = [pkg, *rel.parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = p
    return mods


def _target(mod: str, is_pkg: bool, node) -> list[str]:
    """The uavho modules an import statement names (relative imports resolved)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.startswith("uavho")]
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    if node.level:
        base = base[:len(base) - node.level + 1]
        name = ".".join(base + ([node.module] if node.module else []))
    else:
        name = node.module or ""
    if not name.startswith("uavho"):
        return []
    return [name] + [f"{name}.{a.name}" for a in node.names]


def _graph():
    mods = _modules()
    top, inner = {m: set() for m in mods}, []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text())
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            names = [n for n in _target(mod, is_pkg, node) if n in mods and n != mod]
            if node.col_offset == 0:
                top[mod].update(names)
            elif names and not isinstance(getattr(node, "parent", None), ast.If):
                inner.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {names}")
    return top, inner


def test_no_uavho_import_inside_a_function():
    _, inner = _graph()
    assert inner == []


def test_the_module_graph_has_no_cycle():
    top, _ = _graph()
    # a package's own __init__ importing its submodules is not a cycle
    edges = {m: {n for n in deps if not m.startswith(n + ".")} for m, deps in top.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in edges[m]:
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in edges:
        if m not in state:
            visit(m)
