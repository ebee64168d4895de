"""/health (the process answers; needs no API key) and /ready (database reachable, workers alive)."""

from __future__ import annotations

from fastapi import APIRouter

from service.api.deps import DatabaseDep, PoolDep
from service.errors import ApiError, problem_responses
from service.schemas.health import Health, Readiness

router = APIRouter(tags=["health"])  # open to all, with or without API keys
ready_router = APIRouter(tags=["health"])  # needs a key like the other routes (service.api.main)


@router.get("/health", summary="The process answers")
def health() -> Health:
    return Health(status="ok")


@ready_router.get("/ready", summary="Ready for designs", responses=problem_responses(503))
def ready(database: DatabaseDep, pool: PoolDep) -> Readiness:
    try:
        database.ping()
    except Exception as error:
        raise ApiError(503, f"The database is not reachable: {error}", title="Not ready") from None
    alive = pool.alive()
    if alive < pool.size:
        raise ApiError(
            503,
            f"{alive} of {pool.size} worker processes are alive and warmed up; the others are starting.",
            title="Not ready",
        )
    return Readiness(status="ready", database="ok", workers=pool.size, workers_alive=alive)
