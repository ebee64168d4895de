"""All routers, assembled."""

from fastapi import APIRouter, Depends

from service.api.deps import authenticate, known_query_only
from service.api.routes import analyses, comparisons, designs, exports, health, studies
from service.errors import problem_responses

# Every route needs the caller's API key when the service has keys; only /health is
# open (health.router is included beside this one, by the app). No route takes query
# parameters it does not declare.
api_router = APIRouter(
    dependencies=[Depends(authenticate), Depends(known_query_only)],
    responses=problem_responses(401),
)
api_router.include_router(designs.router)
api_router.include_router(exports.router)
api_router.include_router(comparisons.router)
api_router.include_router(studies.router)
api_router.include_router(analyses.router)
api_router.include_router(health.ready_router)
