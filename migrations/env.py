"""Alembic environment: the revisions in versions/ are the schema of the service."""

from __future__ import annotations

from logging.config import fileConfig

from alembic import context

from service.config import get_settings
from service.db.database import Database
from service.db.models import Base

config = context.config
if config.config_file_name is not None and config.attributes.get("configure_logging", True):
    fileConfig(config.config_file_name, disable_existing_loggers=False)


def run_migrations_online() -> None:
    url = config.get_main_option("sqlalchemy.url") or get_settings().database_url
    database = Database(url)
    try:
        with database.engine.connect() as connection:
            # render_as_batch: SQLite alters a table by copying it; batch mode does that.
            context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True)
            with context.begin_transaction():
                context.run_migrations()
    finally:
        database.dispose()


if context.is_offline_mode():
    raise SystemExit("offline (--sql) migrations are not supported; run them against a database")
run_migrations_online()
