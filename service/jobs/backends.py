"""Which :class:`~service.jobs.backend.Backend` runs the designs, chosen once from the settings."""

from __future__ import annotations

import logging

from service.config import Settings
from service.db.database import Database
from service.jobs.backend import Backend
from service.jobs.cluster import DaskPool
from service.jobs.pool import WorkerPool

logger = logging.getLogger(__name__)


def make_backend(settings: Settings, database: Database) -> Backend:
    """The Dask backend when ``DSE_DASK_SCHEDULER`` is set, else local worker processes."""
    if settings.dask_scheduler:
        logger.info("designs run on the Dask cluster at %s", settings.dask_scheduler)
        return DaskPool(settings, database)
    logger.info("%d worker process(es)", settings.workers)
    return WorkerPool(settings, database)
