"""The service's layers, read from its sources with ast (every import, those inside functions too):
the routes never touch the ORM, only the stores read tables, and the stores know nothing of the API's schemas."""

from __future__ import annotations

import ast
from pathlib import Path

from test_service_imports import ROOT, import_names, module_name

ORM = ("sqlalchemy", "service.db.models")
SESSIONS = ("reading", "writing")  # service.db.database.Database's sessions: how a table is read


def modules(*packages: str) -> dict[str, Path]:
    return {module_name(path): path for package in packages for path in (ROOT / package).rglob("*.py")}


def imports(module: str, path: Path) -> set[str]:
    """Every module ``module`` names in an import statement, wherever the statement is (``TYPE_CHECKING`` too)."""
    return import_names(module, path, ast.walk(ast.parse(path.read_text(encoding="utf-8"))))


def session_calls(path: Path) -> list[int]:
    """The lines that call ``.reading()`` or ``.writing()``: where a module opens a session."""
    return [
        node.lineno
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in SESSIONS
    ]


def within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == prefix or name.startswith(prefix + ".") for prefix in prefixes)


def offenders(scope: tuple[str, ...], forbidden: tuple[str, ...], exempt: tuple[str, ...] = ()) -> dict[str, set[str]]:
    """The modules of ``scope`` (not ``exempt``) that import one of ``forbidden``, with what they import."""
    found = {}
    for module, path in modules(*(prefix.replace(".", "/") for prefix in scope)).items():
        if within(module, exempt):
            continue
        bad = {name for name in imports(module, path) if within(name, forbidden)}
        if bad:
            found[module] = bad
    return found


def test_the_rules_read_the_imports_they_judge() -> None:
    """The rules below cannot pass vacuously: the reader sees what the stores and routes do import."""
    found = modules("service")
    assert imports("service.store.repository", found["service.store.repository"]) >= {
        "sqlalchemy",
        "service.db.models",
        "service.store.base",
    }
    assert "service.store.repository" in imports("service.api.routes.designs", found["service.api.routes.designs"])
    assert session_calls(found["service.store.base"])
    assert offenders(("service.store",), ORM)  # the stores are where the ORM is used


def test_no_route_imports_the_orm() -> None:
    assert offenders(("service.api",), ORM) == {}


def test_only_the_stores_read_tables() -> None:
    """Outside service/store/ (and service/db/, which declares the tables) no module imports the ORM
    or opens a session of the database."""
    scope, exempt = ("service", "dse_cli"), ("service.store", "service.db")
    assert offenders(scope, ORM, exempt) == {}
    sessions = {
        module: lines
        for module, path in modules(*scope).items()
        if not within(module, exempt) and (lines := session_calls(path))
    }
    assert sessions == {}


def test_the_stores_import_no_schemas() -> None:
    assert offenders(("service.store",), ("service.schemas", "service.api")) == {}
