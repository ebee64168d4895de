"""The Dask distributed backend: designs run on the workers of a Dask cluster.

Chosen by ``DSE_DASK_SCHEDULER=tcp://host:port``. A dispatcher thread in the service
1. claims queued designs, as many as the cluster has worker threads free, each under
   a dispatch token of its own, and submits :func:`service.jobs.remote.run_design`
   for it (``fire_and_forget``: a design keeps running if the service stops);
2. renews the lease of designs submitted but not yet started (the token still owns
   them; once started, the task renews its own lease under its own id), and
3. requeues designs whose lease expired: their Dask worker died, or the task was lost.

Dask itself reschedules the task of a worker that died; that second execution finds
the run taken over (or requeued) and drops out without writing, so a design's attempt
runs at most once and the requeued attempt runs on a live worker.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
import uuid
from typing import Any

from service.config import Settings
from service.db.database import Database
from service.db.types import utc_now
from service.jobs.backend import Backend
from service.jobs.remote import run_design

logger = logging.getLogger(__name__)

CONNECT_TIMEOUT_SECONDS = 10
CLOSE_TIMEOUT_SECONDS = 5  # a scheduler that is gone must not hold up the service's shutdown


class DaskPool(Backend):
    """Designs on the workers of a Dask cluster."""

    def __init__(self, settings: Settings, database: Database):
        if not settings.dask_scheduler:
            raise ValueError("DaskPool needs DSE_DASK_SCHEDULER")
        super().__init__(settings, database)
        self.address = settings.dask_scheduler
        self._server_id = uuid.uuid4().hex[:12]
        self._tokens = itertools.count(1)
        self._inflight: dict[str, Any] = {}  # dispatch token → distributed.Future
        self._workers = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def size(self) -> int:
        """At least one Dask worker is needed; /ready is 503 until one is connected."""
        return max(1, self._workers)

    def alive(self) -> int:
        return self._workers

    def start(self) -> None:
        self.reap()
        self._thread = threading.Thread(target=self._dispatch, name="dse-dask-dispatcher", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop dispatching. Designs already on the cluster run on and store their results."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def _dispatch(self) -> None:
        # The client lives in this thread only: distributed runs its own event loop beside it.
        from distributed import Client

        client = None
        last_round = 0.0
        try:
            while not self._stop.wait(self.settings.poll_seconds):
                try:
                    if client is None:
                        client = Client(self.address, timeout=CONNECT_TIMEOUT_SECONDS, set_as_default=False)
                        logger.info("connected to the Dask scheduler at %s", self.address)
                    if time.monotonic() - last_round >= self.settings.heartbeat_seconds:
                        last_round = time.monotonic()
                        self.designs.heartbeat(list(self._inflight), utc_now())
                        self.reap()
                    self._submit(client)
                except Exception:
                    # An unreachable scheduler or database must not end dispatching; /ready reports it.
                    logger.exception("dispatch round failed")
        finally:
            if client is not None:
                client.close(timeout=CLOSE_TIMEOUT_SECONDS)

    def _submit(self, client: Any) -> None:
        from distributed import fire_and_forget

        nthreads = client.nthreads()
        self._workers = len(nthreads)
        for token, future in list(self._inflight.items()):
            if future.done():
                if future.status == "error":
                    logger.error("Dask task %s failed: %s", future.key, future.exception())
                del self._inflight[token]
        while len(self._inflight) < sum(nthreads.values()):
            token = f"dask-{self._server_id}-{next(self._tokens)}"
            claim = self.designs.claim_next(token, utc_now())
            if claim is None:
                return
            future = client.submit(
                run_design,
                self.settings.database_url,
                claim,
                self.settings.heartbeat_seconds,
                key=f"dse-design-{claim.design_id}-attempt-{claim.attempt}-{token}",
                pure=False,
            )
            fire_and_forget(future)
            self._inflight[token] = future
            logger.info("design %s: attempt %s sent to Dask", claim.design_id, claim.attempt)
