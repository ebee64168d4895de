"""Typed dependencies of the routes; tests may replace them with ``dependency_overrides``."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from service.config import Settings
from service.db.database import Database
from service.jobs.pool import WorkerPool


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_database(request: Request) -> Database:
    return request.app.state.database


def get_pool(request: Request) -> WorkerPool:
    return request.app.state.pool


def read_session(database: Annotated[Database, Depends(get_database)]) -> Iterator[Session]:
    with database.reading() as session:
        yield session


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]
PoolDep = Annotated[WorkerPool, Depends(get_pool)]
ReadSession = Annotated[Session, Depends(read_session)]
