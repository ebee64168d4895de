"""All routers, assembled."""

from fastapi import APIRouter, Depends

from service.api.deps import authenticate
from service.api.routes import analyses, designs, exports, health

# Every route needs the caller's API key when the service has keys; only /health is
# open (health.router is included beside this one, by the app).
api_router = APIRouter(dependencies=[Depends(authenticate)])
api_router.include_router(designs.router)
api_router.include_router(exports.router)
api_router.include_router(analyses.router)
api_router.include_router(health.ready_router)
