"""The import graph of linkbench's own modules, read from the source with ``ast`` (nothing is
imported), for the architecture tests: every import statement counts, lazy ones inside functions
included."""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("framework", "backends")


@dataclass(frozen=True)
class Import:
    """One import statement: the importing module, the imported module, the line, and whether it
    runs when the module is loaded (top level) or later (inside a function)."""

    source: str
    target: str
    line: int
    top_level: bool


def module_name(path: Path) -> str:
    """``framework/core/stages.py`` -> ``framework.core.stages``; a package's ``__init__.py``
    names the package."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    """Every Python module of the first-party packages, by dotted name."""
    return {module_name(path): path for package in PACKAGES
            for path in sorted((ROOT / package).rglob("*.py"))}


def _resolve(node: ast.ImportFrom, source: str, is_package: bool) -> str:
    if node.level == 0:
        return node.module or ""
    base = source.split(".")
    base = base if is_package else base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(node: ast.AST, source: str, is_package: bool, known: set[str]) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom):
        base = _resolve(node, source, is_package)
        # "from framework.harness.measure import light as measure_light" imports a module, not a name
        return [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
    return []


def imports_of(name: str, path: Path, known: set[str]) -> list[Import]:
    """Every import in one module; ``top_level`` is False inside functions and classes' methods."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    found: list[Import] = []

    def visit(node: ast.AST, top: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                   ast.Lambda))
            for target in _targets(child, name, is_package, known):
                found.append(Import(name, target, child.lineno, top))
            visit(child, inner)

    visit(tree, True)
    return found


def import_graph() -> list[Import]:
    """All imports of all first-party modules."""
    found = modules()
    known = set(found)
    return [imp for name, path in found.items() for imp in imports_of(name, path, known)]


def backend_imports(directory: Path, base: Path = ROOT) -> list[str]:
    """``file:line imports target`` for every import of a ``backends`` module (lazy ones
    included) in the Python files under ``directory``, named relative to ``base``."""
    known = set(modules())
    found = []
    for path in sorted(directory.rglob("*.py")):
        name = ".".join(path.relative_to(base).with_suffix("").parts)
        for imp in imports_of(name, path, known):
            if imp.target.split(".")[0] == "backends":
                found.append(f"{path.relative_to(base)}:{imp.line} imports {imp.target}")
    return found


def first_party(target: str, known: set[str]) -> str | None:
    """The first-party module an import target names (itself, or the package it is in)."""
    while target:
        if target in known:
            return target
        target = target.rpartition(".")[0]
    return None


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in edges.get(node, ()):
            if nxt not in index:
                connect(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(edges):
        if node not in index:
            connect(node)
    return found
