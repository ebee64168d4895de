"""The Alembic revisions build exactly the tables that the models declare, and revision 0003 keeps old designs."""

from __future__ import annotations

import json

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from service_problems import quick

from service.db import migrate
from service.db.database import Database
from service.db.models import Base
from service.store.problems import stored_problem
from service.store.repository import DesignStore

pytestmark = pytest.mark.both_databases


def test_the_migrated_schema_matches_the_models(database_url: str) -> None:
    migrate.upgrade(database_url)
    engine = sa.create_engine(database_url)
    try:
        with engine.connect() as connection:
            differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    finally:
        engine.dispose()
    assert differences == []


def test_revision_0003_moves_the_options_into_the_stored_problem(database_url: str) -> None:
    config = migrate.alembic_config(database_url)
    command.upgrade(config, "0002")
    document = quick()
    options = document.pop("options", {"max_iterations": 7})
    engine = sa.create_engine(database_url)
    try:
        with engine.begin() as connection:
            connection.execute(
                sa.text(
                    "INSERT INTO designs (status, problem, options, request_hash, attempt, cancel_requested,"
                    " created_at) VALUES ('queued', :problem, :options, 'x', 1, false, '2026-01-01 00:00:00')"
                ),
                {"problem": json.dumps(document), "options": json.dumps(options)},
            )
    finally:
        engine.dispose()
    command.upgrade(config, "head")
    database = Database(database_url)
    try:
        (design,) = DesignStore(database).page(None, 10, 0)[0]
        assert design.problem["options"] == options
        assert stored_problem(design).options.model_dump(exclude_unset=True) == options
    finally:
        database.dispose()


def test_revision_0008_keeps_sending_the_designs_of_studies_to_the_endpoints_made_before(database_url: str) -> None:
    command.upgrade(migrate.alembic_config(database_url), "0007")
    engine = sa.create_engine(database_url)
    try:
        with engine.begin() as connection:
            connection.execute(
                sa.text(
                    "INSERT INTO webhook_endpoints (url, events, secret, enabled, created_at)"
                    " VALUES ('http://127.0.0.1/hook', '[\"design.finished\"]', 'whsec_x', true, '2026-01-01 00:00:00')"
                )
            )
        migrate.upgrade(database_url)
        with engine.connect() as connection:
            assert connection.execute(sa.text("SELECT study_designs FROM webhook_endpoints")).scalars().all() == [True]
    finally:
        engine.dispose()
