"""The function a Dask worker runs for one claimed design.

It is a plain module-level function, so any ``dask worker`` with the project
installed can import it. It opens its own connection to the service's database,
takes the run over from the dispatch token it was claimed with
(:meth:`~service.store.repository.DesignStore.hand_over`), renews the run's lease itself, and runs the
design with the same code as the service's own worker processes
(:func:`service.jobs.worker.run_claimed`): progress, history and the result are
written by the task, every write fenced by (status, attempt, worker id).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import uuid

from service.db.database import Database
from service.db.types import utc_now
from service.jobs.worker import run_claimed
from service.store.repository import Claim, DesignStore, TransitionError

logger = logging.getLogger(__name__)

DONE = "done"
DROPPED = "dropped"  # the run was no longer this task's: a duplicate, or requeued meanwhile


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except ValueError:  # called outside a Dask worker (tests, a debugger)
        return f"{socket.gethostname()}-{os.getpid()}"


def run_design(database_url: str, claim: Claim, heartbeat_seconds: float) -> str:
    """Run ``claim`` to its end on this Dask worker; return :data:`DONE` or :data:`DROPPED`."""
    execution_id = f"dask-{_worker_name()}-{uuid.uuid4().hex[:8]}"[-64:]
    database = Database(database_url)
    designs = DesignStore(database)
    try:
        try:
            run = designs.hand_over(claim, execution_id, utc_now())
        except TransitionError as error:
            logger.info("design %s: not started: %s", claim.design_id, error)
            return DROPPED
        stop = threading.Event()
        renewer = threading.Thread(
            target=_renew_lease, args=(designs, execution_id, heartbeat_seconds, stop), daemon=True
        )
        renewer.start()
        try:
            run_claimed(designs, run, interrupted=lambda: False)
        except TransitionError as error:
            logger.warning("design %s: result dropped: %s", claim.design_id, error)
            return DROPPED
        finally:
            stop.set()
            renewer.join()
        return DONE
    finally:
        database.dispose()


def _renew_lease(designs: DesignStore, execution_id: str, every: float, stop: threading.Event) -> None:
    # A killed worker renews nothing: its lease expires and the service requeues the design.
    while not stop.wait(every):
        try:
            designs.heartbeat([execution_id], utc_now())
        except Exception:
            logger.exception("lease renewal of %s failed", execution_id)
