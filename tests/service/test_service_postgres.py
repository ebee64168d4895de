"""PostgreSQL as the database: its column types, concurrent claims, and two
``dse serve`` processes sharing one database without running a design twice.

Each test has a database of its own on the local server (skipped, saying so,
when no PostgreSQL server answers); the queue and API tests of the other
modules run on PostgreSQL too (``BOTH_DATABASES`` in conftest.py)."""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path

from service_problems import quick, stubborn
from service_support import Server, wait_status
from sqlalchemy import func, select, text

from dse_engine import DesignLimits, ProblemDocument
from service.db import migrate
from service.db.database import Database
from service.db.models import Design, DesignIteration, GainMatrix
from service.db.types import utc_now
from service.status import Status
from service.store.repository import DesignStore


def migrated(url: str) -> Database:
    migrate.upgrade(url)
    return Database(url)


def test_the_migrations_give_exact_column_types(postgres_url: str) -> None:
    database = migrated(postgres_url)
    try:
        with database.reading() as session:
            types = dict(
                session.execute(
                    text(
                        "SELECT table_name || '.' || column_name, data_type FROM information_schema.columns"
                        " WHERE table_schema = current_schema()"
                    )
                ).all()
            )
            revision = session.scalar(text("SELECT version_num FROM alembic_version"))
    finally:
        database.dispose()
    assert revision == migrate.head_revision()
    # Gains are raw float64 bytes; iteration figures are IEEE doubles, not numeric text or float4.
    assert types["gain_matrices.values"] == "bytea"
    for column in ("objective", "complementarity_gap", "spectral_radius", "nmi_max_eigenvalue", "seconds"):
        assert types[f"design_iterations.{column}"] == "double precision"
    assert types["designs.owner"] == "character varying"


def test_concurrent_claimers_take_every_design_exactly_once(postgres_url: str) -> None:
    database = migrated(postgres_url)
    document = ProblemDocument.model_validate(quick())
    ids = {DesignStore(database).submit(document, None, utc_now(), limits=DesignLimits()).design.id for _ in range(40)}
    claimed: list[tuple[str, int]] = []
    lock = threading.Lock()

    def claimer(name: str) -> None:
        own = Database(postgres_url)
        try:
            while (claim := DesignStore(own).claim_next(name, utc_now())) is not None:
                with lock:
                    claimed.append((name, claim.design_id))
        finally:
            own.dispose()

    threads = [threading.Thread(target=claimer, args=(f"w{k}",)) for k in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    database.dispose()
    assert not any(thread.is_alive() for thread in threads)
    counts = Counter(design_id for _, design_id in claimed)
    assert set(counts) == ids and set(counts.values()) == {1}


def test_two_servers_on_one_database_run_each_design_once(postgres_url: str, tmp_path: Path) -> None:
    first = Server(postgres_url, tmp_path / "first.log", workers=1)
    second = Server(postgres_url, tmp_path / "second.log", workers=1)
    try:
        # Long enough (tens of iterations each) for both servers' workers to be busy at once.
        documents = [quick(a=1.0 + k / 20) if k % 4 == 0 else stubborn(30) for k in range(12)]
        ids = [
            (first if k % 2 else second).client.post("/designs", json=document).json()["id"]
            for k, document in enumerate(documents)
        ]
        for design_id in ids:
            done = wait_status(first.client, design_id, "succeeded", "failed")
            assert done["status"] == "succeeded" and done["attempt"] == 1 and done["error"] is None, done
    finally:
        first.stop()
        second.stop()

    database = Database(postgres_url)
    try:
        with database.reading() as session:
            rows = session.scalars(select(Design).where(Design.id.in_(ids))).all()
            assert {row.status for row in rows} == {Status.SUCCEEDED}
            for row in rows:
                attempts = session.execute(
                    select(DesignIteration.attempt, func.count())
                    .where(DesignIteration.design_id == row.id)
                    .group_by(DesignIteration.attempt)
                ).all()
                assert attempts == [(1, row.iterations + 1)]  # one run's history, once
                gains = session.scalar(select(func.count()).where(GainMatrix.design_id == row.id))
                assert gains == (5 if row.outcome == "feasible" else 0)
            servers = Counter(row.worker_id.split("-")[0] for row in rows)
    finally:
        database.dispose()
    print(f"designs run per server process: {dict(servers)}")
    assert sum(servers.values()) == len(ids)
