"""Typed dependencies of the routes; tests may replace them with ``dependency_overrides``."""

from __future__ import annotations

import hmac
from collections.abc import Iterator, Sequence
from typing import Annotated, Protocol

from fastapi import Depends, Request
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from dse_engine import FieldError
from service.config import Settings
from service.db.database import Database
from service.errors import ApiError, summary
from service.store.base import Caller
from service.store.repository import DesignStore
from service.store.studies import StudyStore
from service.store.webhooks import WebhookStore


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


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]
PoolDep = Annotated[Executor, Depends(get_pool)]


_bearer = HTTPBearer(auto_error=False, description="One of DSE_API_KEYS, when the service has keys.")


def authenticate(
    request: Request,
    settings: SettingsDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> Caller:
    """The caller, by API key when the service has keys (401 without a valid one), else by host."""
    keys = settings.api_key_list
    if not keys:
        return host_caller(request)
    caller = key_caller(keys, credentials.credentials if credentials else "")
    if caller is None:
        raise ApiError(
            401,
            "This service needs an API key: send `Authorization: Bearer <key>` with one of its keys.",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return caller


def host_caller(request: Request) -> Caller:
    """The caller of a service without API keys: known by its address."""
    return Caller.of_host(request.client.host if request.client else "unknown")


def key_caller(keys: Sequence[str], given: str) -> Caller | None:
    """The holder of ``given`` when it is one of ``keys``, else None; the dashboard checks its keys here too."""
    matched = False
    for key in keys:  # every key is compared, in constant time, whichever matches
        matched |= hmac.compare_digest(given.encode(), key.encode())
    return Caller.of_key(given) if matched else None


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


# The stores a route receives, bound to its caller: they read only what the caller may see.


def design_store(database: DatabaseDep, caller: CallerDep) -> DesignStore:
    return DesignStore(database, caller)


def study_store(database: DatabaseDep, caller: CallerDep) -> StudyStore:
    return StudyStore(database, caller)


def webhook_store(database: DatabaseDep, caller: CallerDep) -> WebhookStore:
    return WebhookStore(database, caller)


DesignsDep = Annotated[DesignStore, Depends(design_store)]
StudiesDep = Annotated[StudyStore, Depends(study_store)]
WebhooksDep = Annotated[WebhookStore, Depends(webhook_store)]
