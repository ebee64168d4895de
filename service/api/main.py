"""Every router, assembled: one per resource, each with its schemas in :mod:`service.schemas`."""

from fastapi import APIRouter, Depends

from service.api import docs
from service.api.deps import authenticate, known_query_only
from service.api.routes import analyses, comparisons, designs, health, studies, webhooks
from service.errors import problem_responses

# Every route needs the caller's API key when the service has keys; only /health and the
# docs are open. No route takes query parameters it does not declare.
authenticated = APIRouter(
    dependencies=[Depends(authenticate), Depends(known_query_only)],
    responses=problem_responses(401),
)
authenticated.include_router(designs.router)
authenticated.include_router(designs.plots_router)
authenticated.include_router(comparisons.router)
authenticated.include_router(studies.router)
authenticated.include_router(analyses.router)
authenticated.include_router(webhooks.router)
authenticated.include_router(health.ready_router)

api_router = APIRouter()
api_router.include_router(health.router)
api_router.include_router(docs.router)
api_router.include_router(authenticated)
