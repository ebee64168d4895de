"""Typed dependencies of the routes; tests may replace them with ``dependency_overrides``."""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated, Protocol

from fastapi import Depends, Request
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from dse_engine import FieldError
from service.config import Settings
from service.db.database import Database
from service.errors import ApiError, summary
from service.store.repository import DesignRepository


class Executor(Protocol):
    """What the routes need of the design executor: the local pool or the Dask backend."""

    @property
    def size(self) -> int: ...

    def alive(self) -> int: ...


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_database(request: Request) -> Database:
    return request.app.state.database


def get_pool(request: Request) -> Executor:
    return request.app.state.pool


def get_repository(database: Annotated[Database, Depends(get_database)]) -> DesignRepository:
    return DesignRepository(database)


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]
PoolDep = Annotated[Executor, Depends(get_pool)]
RepositoryDep = Annotated[DesignRepository, Depends(get_repository)]


@dataclass(frozen=True)
class Caller:
    """Who is calling: ``owner`` is stored with the designs it submits."""

    owner: str  # the SHA-256 (hex) of the API key, or "host:<address>" without keys
    sees_all: bool  # without keys every caller sees every design

    @property
    def only_own(self) -> str | None:
        """The owner to filter designs by, or None when the caller sees all of them."""
        return None if self.sees_all else self.owner


def key_owner(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


_bearer = HTTPBearer(auto_error=False, description="One of DSE_API_KEYS, when the service has keys.")


def authenticate(
    request: Request,
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Caller:
    """The caller, by API key when the service has keys (401 without a valid one), else by host."""
    keys = settings.api_key_list
    if not keys:
        host = request.client.host if request.client else "unknown"
        return Caller(owner=f"host:{host}"[:64], sees_all=True)
    given = credentials.credentials.encode() if credentials else b""
    matched = False
    for key in keys:  # every key is compared, in constant time, whichever matches
        matched |= hmac.compare_digest(given, key.encode())
    if not matched:
        raise ApiError(
            401,
            "This service needs an API key: send `Authorization: Bearer <key>` with one of its keys.",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return Caller(owner=key_owner(given.decode()), sees_all=False)


CallerDep = Annotated[Caller, Depends(authenticate)]


def _query_names(dependant: Dependant) -> Iterator[str]:
    yield from (param.alias for param in dependant.query_params)
    for sub in dependant.dependencies:
        yield from _query_names(sub)


def known_query_only(request: Request) -> None:
    """422 for a query parameter the route does not take: a misspelt ``?stauts=`` must not
    be ignored silently."""
    route = request.scope.get("route")
    if not isinstance(route, APIRoute):
        return
    known = set(_query_names(route.dependant))
    unknown = sorted(set(request.query_params) - known)
    if unknown:
        errors = [FieldError(f"query.{name}", f"query.{name}: not a parameter of this endpoint") for name in unknown]
        raise ApiError(422, f"The request is invalid: {summary(errors)}.", title="Invalid request", errors=errors)


# The key of ``Session.info`` that holds the owner whose designs the session may read.
OWNER = "dse_owner"


def read_session(database: DatabaseDep, caller: CallerDep) -> Iterator[Session]:
    """A read session scoped to the caller: :func:`service.api.lookups.find_design` sees only its designs."""
    with database.reading() as session:
        session.info[OWNER] = caller.only_own
        yield session


ReadSession = Annotated[Session, Depends(read_session)]
