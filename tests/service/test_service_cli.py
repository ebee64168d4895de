"""The ``dse`` console script: the service's commands beside the engine's."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

from service_problems import quick

from service.db import migrate

DSE = str(Path(sys.executable).with_name("dse"))


def run(*args: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([DSE, *args], capture_output=True, text=True, env={**os.environ, **env}, timeout=120)


def test_db_upgrade_creates_the_schema_with_alembic(tmp_path: Path) -> None:
    path = tmp_path / "fresh.db"
    result = run("db", "upgrade", DSE_DATABASE_URL=f"sqlite:///{path}")
    assert result.returncode == 0, result.stderr
    with sqlite3.connect(path) as connection:
        tables = {name for (name,) in connection.execute("SELECT name FROM sqlite_master")}
        (revision,) = connection.execute("SELECT version_num FROM alembic_version").fetchone()
        (journal,) = connection.execute("PRAGMA journal_mode").fetchone()
    assert {"designs", "design_iterations", "gain_matrices"} <= tables
    assert revision == migrate.head_revision() and journal == "wal"
    assert run("db", "upgrade", DSE_DATABASE_URL=f"sqlite:///{path}").returncode == 0


def test_engine_commands_still_work(tmp_path: Path) -> None:
    problem = tmp_path / "problem.json"
    problem.write_text(json.dumps(quick()))
    result = run("analyze", str(problem))
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["jointly_detectable"] is True
    help_text = run("--help").stdout
    for command in ("analyze", "design", "simulate", "example", "serve", "db"):
        assert command in help_text


def test_invalid_settings_are_reported_by_name(tmp_path: Path) -> None:
    result = run("serve", DSE_WORKERS="0", DSE_DATABASE_URL=f"sqlite:///{tmp_path / 'x.db'}")
    assert result.returncode == 2
    assert "DSE_WORKERS" in result.stderr
