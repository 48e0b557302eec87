"""The package's import structure: no import cycle, no module importing another's private
names, and :mod:`pebs.world` standing alone. Read from the source with :mod:`ast` (imports
inside functions count too); nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "pebs"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def resolve(name: str) -> str | None:
    """The pebs module an imported dotted name lies in (a module, or a name in one)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports(module: str) -> list[tuple[str, str | None]]:
    """``(imported module, imported name or None)`` for every pebs import in ``module``,
    wherever it stands (top level or inside a function)."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names if a.name.split(".")[0] == "pebs"]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            if base.split(".")[0] != "pebs":
                continue
            for alias in node.names:
                full = f"{base}.{alias.name}"
                out.append((full, None) if full in MODULES else (base, alias.name))
    return out


def packages_of(module: str, importer: str) -> set[str]:
    """The packages whose ``__init__`` importing ``module`` runs first (``pebs.a.b`` -> pebs,
    pebs.a), but not those ``importer`` lies in: they are being imported already (a package's
    modules importing each other is the usual package, not a cycle)."""
    parts = module.split(".")
    above = {".".join(parts[:k]) for k in range(1, len(parts))} & set(MODULES)
    return {p for p in above if not importer.startswith(p + ".")}


# an edge per import, and from each module to the packages above what it imports (importing
# it runs them)
GRAPH = {
    m: ({resolve(target) for target, _ in imports(m)} | {p for target, _ in imports(m) for p in packages_of(target, m)})
    - {None, m}
    for m in MODULES
}


def test_no_import_cycle():
    """Depth-first search for a back edge; a package's __init__ is a module like any other."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(GRAPH[m]):
            if state.get(n) == 1:
                cycle = stack[stack.index(n) :] + [n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)


def test_no_private_name_imported_from_another_module():
    found = [
        f"{m} imports {target}.{name}"
        for m in MODULES
        for target, name in imports(m)
        if name is not None and name.startswith("_") and not name.startswith("__") and target != m
    ]
    found += [
        f"{m} imports {target}"
        for m in MODULES
        for target, _ in imports(m)
        if any(part.startswith("_") and not part.startswith("__") for part in target.split("."))
    ]
    assert not found, "\n".join(found)


# Modules that import nothing of pebs: the root package (its __init__ runs before any module),
# and the atomic file writes (stdlib only) that the world's polygon and map files are written with.
LEAVES = {"pebs", "pebs.io"}


def test_leaves_import_nothing_of_pebs():
    assert {m: GRAPH[m] for m in LEAVES} == {m: set() for m in LEAVES}


def test_world_imports_nothing_else_of_pebs():
    world = [m for m in MODULES if m == "pebs.world" or m.startswith("pebs.world.")]
    assert len(world) > 5, "pebs.world is missing"
    outside = [
        f"{m} imports {n}"
        for m in world
        for n in GRAPH[m]
        if not (n == "pebs.world" or n.startswith("pebs.world.") or n in LEAVES)
    ]
    assert not outside, "\n".join(outside)
