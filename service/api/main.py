"""All routers, assembled."""

from fastapi import APIRouter

from service.api.routes import analyses, designs, health

api_router = APIRouter()
api_router.include_router(designs.router)
api_router.include_router(analyses.router)
api_router.include_router(health.router)
