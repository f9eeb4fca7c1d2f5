"""The layout shows the data flow: each stage imports only the stages before it, and no two
modules import each other (directly or in a ring), lazy imports inside functions included.

scans -> environment -> occupancy -> robot -> world -> ik -> planning -> manual -> compare ->
schedule -> viz -> sweep -> cli (and the shared base modules below them all)."""

from __future__ import annotations

import ast
from pathlib import Path

import flexdrake

ROOT = Path(flexdrake.__file__).parent
#: stage -> rank; a module may import a stage of its rank or lower
RANK = {
    "errors": 0,
    "results": 0,
    "config": 0,
    "nurbs": 0,
    "progress": 0,
    "scans": 1,
    "environment": 2,
    "occupancy": 3,
    "robot": 4,
    "world": 5,
    "ik": 6,
    "planning": 7,
    "manual": 8,
    "compare": 9,
    "schedule": 10,
    "viz": 11,
    "sweep": 12,
    "cli": 13,
    "__main__": 14,
}


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(("flexdrake", *parts)).removesuffix(".__init__")
        out[name] = p
    return out


def _imports(path: Path, modules: dict) -> set[str]:
    """The flexdrake modules ``path`` imports (a ``from pkg import name`` of a submodule
    counts as that submodule)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if not node.module.startswith("flexdrake"):
                continue
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.add(sub if sub in modules else node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("flexdrake"))
    return {m for m in found if m in modules}


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_every_module_has_a_stage():
    stages = {_stage(m) for m in _modules()} - {"__init__"}
    assert stages <= set(RANK), stages - set(RANK)


def test_no_stage_imports_a_later_stage():
    modules = _modules()
    up = []
    for m, p in modules.items():
        a = _stage(m)
        if a == "__init__":
            continue
        for b in _imports(p, modules):
            sb = _stage(b)
            if sb != "__init__" and RANK[sb] > RANK[a]:
                up.append(f"{m} -> {b}")
    assert not up, up


def test_no_import_cycles_between_modules():
    """Package __init__ modules re-export their submodules; edges into them are left out so
    that a submodule importing its own package's name is not a ring."""
    import networkx as nx

    modules = _modules()
    g = nx.DiGraph()
    for m, p in modules.items():
        for b in _imports(p, modules):
            if b != m and not (Path(modules[b]).name == "__init__.py"):
                g.add_edge(m, b)
    cycles = list(nx.simple_cycles(g))
    assert not cycles, cycles[:10]
