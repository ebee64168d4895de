"""Fixtures: a migrated database per test (a SQLite file, or a fresh PostgreSQL
database), the app in-process (TestClient) and the real server (``dse serve``) in
a subprocess on a free loopback port. Worker processes are real in both; nothing
of ours is mocked.

Tests marked ``both_databases`` (a module's ``pytestmark``) run on both; PostgreSQL
is the server on 127.0.0.1:5432 (or ``DSE_TEST_POSTGRES_URL``), and its tests are
skipped, saying so, where no server answers there.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from service_support import FAST, PostgresServer, Server

from service.app import create_app
from service.config import Settings
from service.db import migrate
from service.db.database import Database


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """A test marked ``both_databases`` runs once on SQLite and once on PostgreSQL."""
    if "database_backend" in metafunc.fixturenames and metafunc.definition.get_closest_marker("both_databases"):
        metafunc.parametrize("database_backend", ["sqlite", "postgresql"], indirect=True)


@pytest.fixture(scope="session")
def postgres_server() -> PostgresServer:
    server = PostgresServer.find()
    if server is None:
        pytest.skip(f"no PostgreSQL server answers at {PostgresServer.where()}; its tests are skipped")
    return server


@pytest.fixture
def postgres_url(postgres_server: PostgresServer) -> Iterator[str]:
    """A fresh PostgreSQL database for one test, dropped afterwards."""
    with postgres_server.scratch_database() as url:
        yield url


@pytest.fixture
def database_backend(request: pytest.FixtureRequest) -> str:
    return getattr(request, "param", "sqlite")


@pytest.fixture
def database_url(database_backend: str, request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if database_backend == "postgresql":
        return request.getfixturevalue("postgres_url")
    return f"sqlite:///{tmp_path / 'dse.db'}"


@pytest.fixture
def database(database_url: str) -> Iterator[Database]:
    migrate.upgrade(database_url)
    database = Database(database_url)
    yield database
    database.dispose()


@pytest.fixture
def make_client(database_url: str) -> Iterator[Callable[..., TestClient]]:
    """Start the app in-process with real worker processes; ``make_client(workers=2)``."""
    clients: list[TestClient] = []

    def make(**overrides: Any) -> TestClient:
        settings = Settings(database_url=database_url, **{"workers": 1, **FAST, **overrides})
        client = TestClient(create_app(settings))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def start_server(database_url: str, tmp_path: Path) -> Iterator[Callable[..., Server]]:
    servers: list[Server] = []

    def start(**settings: Any) -> Server:
        server = Server(database_url, tmp_path / "server.log", **{"workers": 1, **settings})
        servers.append(server)
        return server

    yield start
    for server in servers:
        if server.process.poll() is None:
            server.stop()
