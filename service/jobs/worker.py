"""The worker process: claim a queued design, run Algorithm 1 on it, store the result.

Each worker is a separate process (spawned by :class:`service.jobs.pool.WorkerPool`)
with its own database connection, so a long SDP never holds up the API. The run
belongs to the worker only while the design is still ``running`` in the attempt
it claimed: every write checks that, and a worker whose run was taken away (the
design was requeued after its lease expired) drops its result. A worker knows only
the database: the limits a design routes under come with its claim, as the server
that accepted it stored them (:func:`service.store.problems.run_limits`).
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
import time
from collections.abc import Callable

from dse_engine import design
from service.db.database import Database
from service.db.types import utc_now
from service.store.problems import accepted_problem, run_limits
from service.store.repository import Claim, DesignStore, TransitionError

logger = logging.getLogger(__name__)


class Interrupted(Exception):
    """The server has died; the run is left for the next server to requeue."""


def worker_main(database_url: str, worker_id: str, poll_seconds: float) -> None:
    """Entry point of a worker process: run designs until terminated or the server dies."""
    # Ctrl-C in a terminal reaches the whole process group; the server decides when
    # its workers stop (it terminates them and requeues what they were running).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.INFO, format=f"%(levelname)s [{worker_id}] %(message)s")
    parent = multiprocessing.parent_process()

    def interrupted() -> bool:
        # A worker whose server was killed must not outlive it: nobody renews its lease.
        return parent is not None and not parent.is_alive()

    database = Database(database_url)
    designs = DesignStore(database)
    try:
        while not interrupted():
            claim = designs.claim_next(worker_id, utc_now())
            if claim is None:
                time.sleep(poll_seconds)
                continue
            try:
                run_claimed(designs, claim, interrupted)
            except Interrupted:
                logger.info("design %s: interrupted in attempt %s", claim.design_id, claim.attempt)
                break
            except TransitionError as error:
                logger.warning("design %s: result dropped: %s", claim.design_id, error)
    finally:
        database.dispose()


def run_claimed(designs: DesignStore, claim: Claim, interrupted: Callable[[], bool]) -> None:
    """Run one claimed design to its end and record how it ended.

    Raises :class:`Interrupted` when the server has died, and :class:`TransitionError`
    when the run no longer belongs to this worker; in both cases nothing more is written.
    """
    logger.info("design %s: attempt %s started", claim.design_id, claim.attempt)

    def should_stop() -> bool:
        if interrupted():
            raise Interrupted
        return designs.cancel_requested(claim)

    try:
        problem = accepted_problem(claim.document)
        result = design(
            problem,
            on_iteration=lambda record: designs.record(claim, record, utc_now()),
            should_stop=should_stop,
            limits=run_limits(problem, claim.limits),  # the server's, when the design was submitted
        )
    except (Interrupted, TransitionError):
        raise
    except Exception as error:
        # The engine reports numerical trouble as an outcome, so anything raised is a
        # bug that running the design again would only repeat.
        logger.exception("design %s: attempt %s raised", claim.design_id, claim.attempt)
        designs.fail(claim, f"{type(error).__name__}: {error}", utc_now())
        return
    designs.finish(claim, problem, result, utc_now())
    logger.info("design %s: %s (%s)", claim.design_id, result.outcome.value, result.message)
