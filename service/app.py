"""The application factory. Nothing is built at import time: settings, the database
engine and the worker pool are created by :func:`create_app` and its lifespan."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import version

from fastapi import FastAPI

from service.api.body_limit import BodySizeLimit, document_body_limit
from service.api.docs import document_constraints, document_links
from service.api.main import api_router
from service.api.methods import HeadAsGet
from service.config import Settings, get_settings
from service.db import migrate
from service.db.database import Database
from service.errors import install_error_handlers
from service.jobs.backends import make_backend
from service.ui.routes import install as install_dashboard
from service.webhooks.delivery import DeliveryLoop

logger = logging.getLogger(__name__)

DESCRIPTION = """Design distributed state observers (Algorithm 1: iterative SDP with cone
complementarity linearization) for a discrete-time LTI plant watched by a sensor network.

Submit a problem document to `POST /designs`, poll `GET /designs/{id}` (its `progress` shows
J_k, ‖Q_kP_k − I‖ and ρ), then fetch `GET /designs/{id}/gains` and simulate with
`POST /designs/{id}/simulations`. Every error is `application/problem+json`."""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        migrate.upgrade(settings.database_url)
        database = Database(settings.database_url)
        pool = make_backend(settings, database)
        pool.start()
        deliveries = DeliveryLoop(database, settings)  # webhooks: sends the outbox's due messages
        deliveries.start()
        app.state.database = database
        app.state.pool = pool
        try:
            yield
        finally:
            await deliveries.stop()
            pool.stop()
            database.dispose()

    app = FastAPI(
        title="dse",
        version=version("dse"),
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # served by service.api.docs with local assets instead of a CDN's
        redoc_url=None,
    )
    app.state.settings = settings
    install_error_handlers(app)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(HeadAsGet)
    app.include_router(api_router)
    install_dashboard(app)  # /ui: the dashboard, on the same stores and keys as the API
    document_body_limit(app)
    document_links(app)
    document_constraints(app)
    return app
