"""Helpers of the service tests: waiting with a bound, and the real server in a subprocess."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, make_url, text
from sqlalchemy.engine import URL
from sqlalchemy.exc import OperationalError

# Fast clocks so that requeues and polls happen within a test's patience.
FAST = {
    "poll_seconds": 0.05,
    "heartbeat_seconds": 0.25,
    "lease_seconds": 1.5,
}
PATIENCE = 60.0  # seconds any wait may take before the test fails


def wait_for(condition: Callable[[], Any], what: str, timeout: float = PATIENCE) -> Any:
    """Poll ``condition`` until it returns something truthy; fail after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.02)


def wait_status(client: httpx.Client | TestClient, design_id: int, *statuses: str) -> dict[str, Any]:
    def reached() -> dict[str, Any] | None:
        design = client.get(f"/designs/{design_id}").json()
        return design if design["status"] in statuses else None

    return wait_for(reached, f"design {design_id} to be {' or '.join(statuses)}")


def finished(client: httpx.Client, document: dict[str, Any]) -> dict[str, Any]:
    """Submit ``document`` and wait until its design has ended, however it ended."""
    design = client.post("/designs", json=document).json()
    return wait_status(client, design["id"], "succeeded", "failed", "cancelled")


def wait_iterating(client: httpx.Client | TestClient, design_id: int) -> dict[str, Any]:
    """Wait until the design is running and has recorded at least one iteration."""

    def iterating() -> dict[str, Any] | None:
        design = client.get(f"/designs/{design_id}").json()
        progress = design["progress"]
        return design if design["status"] == "running" and progress and progress["index"] >= 1 else None

    return wait_for(
        iterating,
        f"design {design_id} to be running past its start (does service_problems.stubborn still keep the engine busy?)",
    )


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Server:
    """``dse serve`` in a subprocess, as a user starts it, on a temporary database."""

    def __init__(self, database_url: str, log: Path, **settings: Any):
        self.port = free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "DSE_DATABASE_URL": database_url}
        env.update({f"DSE_{key.upper()}": str(value) for key, value in {**FAST, **settings}.items()})
        dse = Path(sys.executable).with_name("dse")
        self.log_path = log
        self._log = log.open("ab")
        self.process = subprocess.Popen(
            [str(dse), "serve", "--port", str(self.port)],
            env=env,
            stdout=self._log,
            stderr=self._log,
        )
        # With API keys, the helper client speaks with the first one.
        keys = str(settings.get("api_keys", "")).split(",")
        headers = {"Authorization": f"Bearer {keys[0].strip()}"} if keys[0].strip() else {}
        self.client = httpx.Client(base_url=self.base_url, timeout=30, headers=headers)
        try:
            wait_for(self._ready, f"the server on port {self.port} to be ready")
        except BaseException:
            self.kill()  # a server that never became ready must not outlive the test
            raise

    def _ready(self) -> bool:
        if self.process.poll() is not None:
            pytest.fail(f"the server exited with code {self.process.returncode}")
        try:
            return self.client.get("/ready").status_code == 200
        except httpx.TransportError:
            return False

    def children(self) -> list[int]:
        """Pids of the server's child processes (its workers, multiprocessing's helper)."""
        pids = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == self.process.pid:
                pids.append(int(stat.parent.name))
        return pids

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=PATIENCE)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.client.close()
        self._log.close()

    def kill(self) -> None:
        self.process.kill()
        self.process.wait()
        self.client.close()
        self._log.close()


class PostgresServer:
    """The PostgreSQL server the tests may use: ``DSE_TEST_POSTGRES_URL``, or the local
    one on 127.0.0.1:5432 as user ``postgres`` or ``root`` (trust authentication).

    Each test gets a database of its own, created here and dropped afterwards.
    """

    DEFAULT_CANDIDATES = (
        "postgresql+psycopg://postgres@127.0.0.1:5432/postgres",
        "postgresql+psycopg://postgres@127.0.0.1:5432/test",
        "postgresql+psycopg://root@127.0.0.1:5432/test",
        "postgresql+psycopg://root@127.0.0.1:5432/postgres",
    )

    def __init__(self, admin_url: URL):
        self.admin_url = admin_url
        self._engine = create_engine(admin_url, isolation_level="AUTOCOMMIT", pool_size=1)

    @classmethod
    def where(cls) -> str:
        return os.environ.get("DSE_TEST_POSTGRES_URL") or "127.0.0.1:5432"

    @classmethod
    def find(cls) -> PostgresServer | None:
        candidates = [os.environ["DSE_TEST_POSTGRES_URL"]] if "DSE_TEST_POSTGRES_URL" in os.environ else []
        for candidate in candidates or cls.DEFAULT_CANDIDATES:
            url = make_url(candidate)
            engine = create_engine(url, connect_args={"connect_timeout": 3})
            try:
                with engine.connect() as connection:
                    can_create = connection.scalar(
                        text("SELECT rolcreatedb OR rolsuper FROM pg_roles WHERE rolname = current_user")
                    )
            except OperationalError:
                continue
            finally:
                engine.dispose()
            if can_create:
                return cls(url)
        return None

    @contextmanager
    def scratch_database(self) -> Iterator[str]:
        name = f"dse_test_{uuid.uuid4().hex[:16]}"
        with self._engine.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
        try:
            yield self.admin_url.set(database=name).render_as_string(hide_password=False)
        finally:
            with self._engine.connect() as connection:
                # FORCE: a worker a test left behind must not keep the database alive.
                connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))


class DaskCluster:
    """A real Dask cluster on loopback: ``dask scheduler`` and ``dask worker`` processes
    (one thread each, no nanny, so that a SIGKILL of a worker is final)."""

    def __init__(self, log_dir: Path, workers: int = 2):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self._log_dir = log_dir
        self._logs: list[Any] = []
        dask = str(Path(sys.executable).with_name("dask"))
        self.scheduler = self._start(
            "scheduler", [dask, "scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard"]
        )
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        for index in range(1, workers + 1):
            name = f"w{index}"
            self.workers[name] = self._start(
                name,
                [
                    *(dask, "worker", self.address, "--name", name, "--nthreads", "1", "--no-nanny"),
                    *("--no-dashboard", "--host", "127.0.0.1", "--death-timeout", "30"),
                ],
            )
        try:
            self.wait_for_workers(workers)
        except BaseException:
            self.stop()  # a cluster that never came up must not outlive the test
            raise

    def _start(self, name: str, command: list[str]) -> subprocess.Popen[bytes]:
        log = (self._log_dir / f"dask-{name}.log").open("ab")
        self._logs.append(log)
        return subprocess.Popen(command, stdout=log, stderr=log, cwd=self._log_dir)

    def worker_count(self) -> int:
        from distributed import Client

        try:
            with Client(self.address, timeout=5, set_as_default=False) as client:
                return len(client.nthreads())
        except OSError:
            return 0

    def wait_for_workers(self, count: int) -> None:
        def connected() -> bool:
            for name, process in [("scheduler", self.scheduler), *self.workers.items()]:
                if process.poll() is not None and process.returncode != -signal.SIGKILL:
                    pytest.fail(f"dask {name} exited with code {process.returncode}; see {self._log_dir}")
            return self.worker_count() == count

        wait_for(connected, f"{count} Dask workers at {self.address}")

    def kill_worker(self, name: str) -> None:
        self.workers[name].send_signal(signal.SIGKILL)
        self.workers[name].wait(timeout=PATIENCE)

    def stop(self) -> None:
        # SIGKILL: the cluster holds nothing of the test's (the database is the service's),
        # and a graceful Dask shutdown takes seconds.
        for process in [*self.workers.values(), self.scheduler]:
            if process.poll() is None:
                process.kill()
            process.wait(timeout=PATIENCE)
        for log in self._logs:
            log.close()
