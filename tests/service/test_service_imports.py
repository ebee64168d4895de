"""The modules of service/, dse_cli/ and dse_engine/ import each other without a circle (every import, read with
ast: those at module level and those inside functions and classes alike; ``if TYPE_CHECKING:`` blocks, which never
run, left out)."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("service", "dse_cli", "dse_engine")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def statements(nodes: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Every statement under ``nodes``, in functions, classes, ``if``, ``try``, ``with`` and loops too, except the
    bodies of ``if TYPE_CHECKING:`` (their ``else`` is kept)."""
    for node in nodes:
        yield node
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from statements(node.orelse)
            continue
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.excepthandler | ast.match_case):
                yield from statements(child.body)
            elif isinstance(child, ast.stmt):
                yield from statements([child])


def import_names(module: str, path: Path, nodes: Iterator[ast.AST]) -> set[str]:
    """The module names the import statements among ``nodes`` name (relative ones resolved against ``module``)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # from . import x, from ..y import z
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return names


def imported(module: str, path: Path, modules: set[str]) -> set[str]:
    """The modules of ``modules`` that ``module`` imports anywhere (a package's __init__ included)."""
    names = import_names(module, path, statements(ast.parse(path.read_text(encoding="utf-8")).body))
    found = set()
    for name in names:
        parts = name.split(".")
        found.update(".".join(parts[:k]) for k in range(1, len(parts) + 1))  # importing a.b.c runs a and a.b too
    return (found & modules) - {module}


def import_graph() -> dict[str, set[str]]:
    paths = {module_name(path): path for package in PACKAGES for path in (ROOT / package).rglob("*.py")}
    return {module: imported(module, path, set(paths)) for module, path in paths.items()}


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One circle of imports, as the modules along it, or None (depth-first search)."""
    visiting: list[str] = []
    done: set[str] = set()

    def visit(module: str) -> list[str] | None:
        if module in visiting:
            return [*visiting[visiting.index(module) :], module]
        if module in done:
            return None
        visiting.append(module)
        for target in sorted(graph[module]):
            if found := visit(target):
                return found
        visiting.pop()
        done.add(module)
        return None

    for module in sorted(graph):
        if found := visit(module):
            return found
    return None


def test_the_graph_is_read_from_the_sources() -> None:
    graph = import_graph()
    assert {"service.app", "service.store.repository", "dse_cli.main"} <= set(graph)
    assert "service.store.repository" in graph["service.jobs.worker"]
    assert "service.jobs.backends" in graph["service.app"]
    assert "dse_engine.synthesis.blocks" in graph["dse_engine.synthesis.block_program"]


def test_no_module_imports_itself_in_a_circle() -> None:
    assert cycle(import_graph()) is None


def test_imports_inside_functions_count_and_type_checking_blocks_do_not() -> None:
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import hidden\nelse:\n    import shown\n"
        "def f():\n    import inside\n"
        "class C:\n    def g(self):\n        try:\n            import deep\n        except ImportError:\n"
        "            import handler\n"
    )
    found = [
        alias.name
        for statement in statements(ast.parse(source).body)
        if isinstance(statement, ast.Import)
        for alias in statement.names
    ]
    assert found == ["shown", "inside", "deep", "handler"]


def test_a_circle_is_found() -> None:
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": set()}) is None
