"""What runs the queued designs: the interface that the local worker pool and the Dask backend share.

The server holds one :class:`Backend` (:func:`service.jobs.backends.make_backend` picks it from the settings);
``/ready`` reads ``size`` and ``alive``, the lifespan calls ``start`` and ``stop``.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod

from service.config import Settings
from service.db.database import Database
from service.db.types import utc_now
from service.store.repository import DesignStore

logger = logging.getLogger(__name__)


class Backend(ABC):
    def __init__(self, settings: Settings, database: Database):
        self.settings = settings
        self.database = database
        self.designs = DesignStore(database)

    @property
    @abstractmethod
    def size(self) -> int:
        """How many designs it runs at once when all is well."""

    @abstractmethod
    def alive(self) -> int:
        """How many of those workers are alive now and ready to start a design at once."""

    @abstractmethod
    def start(self) -> None:
        """Begin running queued designs (and requeue what an earlier server left behind)."""

    @abstractmethod
    def stop(self) -> None:
        """Stop taking designs; what happens to running ones is the backend's to say."""

    def reap(self) -> None:
        """Requeue (or fail, after ``max_attempts``) running designs whose lease has expired."""
        requeued = self.designs.requeue_expired(utc_now(), self.settings.lease_seconds, self.settings.max_attempts)
        if requeued:
            logger.warning("requeued or failed abandoned designs %s", requeued)
