"""Engine and sessions, with the SQLite settings the job queue relies on.

SQLite runs in WAL mode so that readers (the API) never wait for the writer (a
worker recording an iteration). Transactions that write start with
``BEGIN IMMEDIATE``: a deferred transaction that reads and then writes fails at
once with SQLITE_BUSY when another connection committed in between, whatever the
busy timeout, whereas an immediate one waits for the write lock up front.

PostgreSQL (``postgresql+psycopg://``) needs none of this: it runs at its default
READ COMMITTED, and the queue locks the rows it changes (``FOR UPDATE SKIP LOCKED``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event, func, select, text
from sqlalchemy.orm import Session, sessionmaker

BUSY_TIMEOUT_SECONDS = 30


def _configure_sqlite(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Let SQLAlchemy, not the sqlite3 module, decide when transactions begin.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def on_begin(connection: Connection) -> None:
        mode = connection.get_execution_options().get("sqlite_begin", "")
        connection.exec_driver_sql(f"BEGIN {mode}".strip())


class Database:
    """One engine per process; sessions for reading and for writing."""

    def __init__(self, url: str):
        self.url = url
        self.is_sqlite = url.startswith("sqlite")
        connect_args = {"timeout": BUSY_TIMEOUT_SECONDS, "check_same_thread": False} if self.is_sqlite else {}
        # pre_ping: a pooled PostgreSQL connection may have been closed by a server restart.
        self.engine = create_engine(url, connect_args=connect_args, pool_pre_ping=not self.is_sqlite)
        writer = self.engine
        if self.is_sqlite:
            _configure_sqlite(self.engine)
            writer = self.engine.execution_options(sqlite_begin="IMMEDIATE")
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        self._write = sessionmaker(writer, expire_on_commit=False)

    def reading(self) -> Session:
        return self._read()

    @contextmanager
    def writing(self) -> Iterator[Session]:
        """A session in one write transaction, committed on success, rolled back on error."""
        with self._write() as session, session.begin():
            yield session

    def serialise(self, session: Session, name: str) -> None:
        """Hold a lock named ``name`` until the session's transaction ends.

        SQLite's write transactions are serial already (BEGIN IMMEDIATE); PostgreSQL
        takes a transaction-level advisory lock, so that a check-then-insert (the
        per-client queue limit) cannot interleave with another one of the same name.
        """
        if not self.is_sqlite:
            session.execute(select(func.pg_advisory_xact_lock(func.hashtext(name))))

    def ping(self) -> None:
        with self.engine.connect() as connection:
            connection.execute(text("SELECT 1"))

    def dispose(self) -> None:
        self.engine.dispose()
