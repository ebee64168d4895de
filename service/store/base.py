"""What every store shares: one :class:`Database`, the caller it acts for, and a transaction per method.

Like procrastinate's ``JobManager`` over its connector, a store is the only code that talks to its
tables, and each public method is one unit of work: it opens its transaction, commits it (or rolls it
back on error) and returns records (:mod:`service.store.records`), never a session or an ORM row.

A store is bound to a :class:`Caller`: what it reads is only the caller's (with API keys a key sees
only what it made), and what it writes is stored as theirs. The server's own work (workers, the reaper,
the webhook delivery) uses a store bound to :data:`SERVER`, which sees everything.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Self, TypeVar

from sqlalchemy.orm import Session

from service.db.database import Database

# Ids are INTEGER columns: 32 bits on PostgreSQL. A larger id names no row (and would not even bind).
MAX_ID = 2**31 - 1

Row = TypeVar("Row")


@dataclass(frozen=True)
class Caller:
    """Who a store acts for."""

    owner: str | None  # stored with what it makes: the SHA-256 (hex) of its API key, or "host:<address>"
    sees_all: bool  # without API keys every caller sees every design, study and endpoint

    @classmethod
    def of_key(cls, key: str) -> Caller:
        """A caller with an API key: it sees only what that key made; the key itself is never stored."""
        return cls(owner=hashlib.sha256(key.encode()).hexdigest(), sees_all=False)

    @classmethod
    def of_host(cls, host: str) -> Caller:
        """A caller of a service without API keys, known by its address."""
        return cls(owner=f"host:{host}"[:64], sees_all=True)

    @property
    def only_own(self) -> str | None:
        """The owner whose rows the caller may see, or None when it sees all of them."""
        return None if self.sees_all else self.owner


SERVER = Caller(owner=None, sees_all=True)  # the server's own work: it sees every row


class Store:
    """A :class:`Database` seen by one :class:`Caller`; subclasses own their tables."""

    def __init__(self, database: Database, caller: Caller = SERVER):
        self._database = database
        self.caller = caller

    def for_caller(self, caller: Caller) -> Self:
        """The same store, acting for ``caller``."""
        return type(self)(self._database, caller)

    def for_key(self, key: str) -> Self:
        """The same store, acting for the holder of API key ``key``."""
        return self.for_caller(Caller.of_key(key))

    @contextmanager
    def _reading(self) -> Iterator[Session]:
        """A read-only unit of work: one snapshot, closed at the end."""
        with self._database.reading() as session:
            yield session

    @contextmanager
    def _writing(self) -> Iterator[Session]:
        """A write unit of work, committed on success and rolled back on error."""
        with self._database.writing() as session:
            yield session

    def _serialise(self, session: Session, name: str) -> None:
        self._database.serialise(session, name)

    def _visible(self, owner: str | None) -> bool:
        """Whether a row made by ``owner`` is the caller's to see."""
        return self.caller.sees_all or owner == self.caller.owner

    def _row(self, session: Session, table: type[Row], row_id: int, *, for_update: bool = False) -> Row | None:
        """The row of ``table`` with id ``row_id`` if the caller may see it (by its ``owner``), else None."""
        if not 1 <= row_id <= MAX_ID:
            return None
        row: Any = session.get(table, row_id, with_for_update=for_update)
        return row if row is not None and self._visible(row.owner) else None
