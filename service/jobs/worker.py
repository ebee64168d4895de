"""The worker process: claim a queued design, run Algorithm 1 on it, store the result.

Each worker is a separate process (spawned by :class:`service.jobs.pool.WorkerPool`)
with its own database connection, so a long SDP never holds up the API. The run
belongs to the worker only while the design is still ``running`` in the attempt
it claimed: every write checks that, and a worker whose run was taken away (the
design was requeued after its lease expired) drops its result. A worker knows only
the database: the limits a design routes under come with its claim, as the server
that accepted it stored them (:func:`service.store.problems.run_limits`), but for the memory: the worker's own
cap holds its process (:func:`cap_memory`) and its own budget is what the design plans for.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing
import resource
import signal
import time
from collections.abc import Callable
from multiprocessing.synchronize import Event as EventType

import numpy as np

from dse_engine import Problem, design
from service.db.database import Database
from service.db.types import utc_now
from service.store.problems import accepted_problem, run_limits
from service.store.repository import Claim, DesignStore, TransitionError

logger = logging.getLogger(__name__)


class Interrupted(Exception):
    """The server has died; the run is left for the next server to requeue."""


def cap_memory(memory_mb: int) -> None:
    """Cap this process's private writable memory at ``memory_mb``: past it an allocation fails (MemoryError in
    numpy; the native solvers abort the process) instead of the machine running out.

    RLIMIT_DATA (heap, anonymous mappings and thread stacks since Linux 4.7), not RLIMIT_AS: a worker after its
    imports measured VmData 213–295 MB but VmSize 402–483 MB, and after a first small design VmData 259–339 MB but
    VmSize 574–654 MB, with 1–2 BLAS threads. VmSize also counts shared libraries and the address space that each
    thread's malloc arena reserves without using it (64 MB a thread), so an address-space cap would have to allow
    for a baseline that grows with the threads of BLAS and the solvers; the data cap counts what a design's arrays
    take. A min_variance SDP at N·n_x = 200 (about 9 GB unbounded) stops at a 1024 MB data cap within seconds.
    """
    cap = memory_mb * 2**20
    _, hard = resource.getrlimit(resource.RLIMIT_DATA)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)  # a lower cap set from outside (ulimit, a container's) is kept
    resource.setrlimit(resource.RLIMIT_DATA, (cap, cap))


def out_of_memory(memory_mb: int | None) -> str:
    """Why a design that ran out of memory failed; ``memory_mb`` is the worker's cap, None where it is not ours."""
    budget = (
        f"this worker's budget of {memory_mb} MB (DSE_WORKER_MEMORY_MB)"
        if memory_mb is not None
        else "what its process could allocate"
    )
    return (
        f"The design needed more memory than {budget}; it was stopped there, and running it again would stop"
        " at the same place. Give the workers more memory (fewer DSE_WORKERS, or a larger DSE_WORKER_MEMORY_MB on a"
        " machine that has it), or design a smaller problem."
    )


def warm_up() -> None:
    """Run one tiny design, so that the first real one starts at once: importing and first using the design stack
    (cvxpy's canonicalisation, Clarabel, scipy's solvers) takes seconds in a fresh process, and a worker reports
    itself ready (``ready``) only after it."""
    design(Problem.build(0.5 * np.eye(1), [np.eye(1)], []))


def worker_main(
    database_url: str,
    worker_id: str,
    poll_seconds: float,
    memory_mb: int | None = None,
    design_memory_mb: int | None = None,
    ready: EventType | None = None,
) -> None:
    """Entry point of a worker process: run designs until terminated or the server dies.

    ``memory_mb`` caps the process (:func:`cap_memory`); ``design_memory_mb`` is what each design plans for;
    ``ready`` is set once the worker has warmed up (:func:`warm_up`) and claims designs.
    """
    if memory_mb is not None:
        cap_memory(memory_mb)
    # Ctrl-C in a terminal reaches the whole process group; the server decides when
    # its workers stop (it terminates them and requeues what they were running).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=logging.INFO, format=f"%(levelname)s [{worker_id}] %(message)s")
    started = time.perf_counter()
    warm_up()
    logger.info("warmed up in %.1f s: ready for designs", time.perf_counter() - started)
    if ready is not None:
        ready.set()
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
                run_claimed(designs, claim, interrupted, memory_mb, design_memory_mb)
            except Interrupted:
                logger.info("design %s: interrupted in attempt %s", claim.design_id, claim.attempt)
                break
            except TransitionError as error:
                logger.warning("design %s: result dropped: %s", claim.design_id, error)
    finally:
        database.dispose()


def run_claimed(
    designs: DesignStore,
    claim: Claim,
    interrupted: Callable[[], bool],
    memory_mb: int | None = None,
    design_memory_mb: int | None = None,
) -> None:
    """Run one claimed design to its end and record how it ended.

    ``memory_mb`` is the process's memory cap, named when the design runs out of memory; ``design_memory_mb``
    the budget it plans for (None: the engine's default on this machine).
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
            # the server's, when the design was submitted; the memory budget is this worker's
            limits=run_limits(problem, claim.limits, design_memory_mb),
        )
    except (Interrupted, TransitionError):
        raise
    except MemoryError:
        # Nothing is formatted or logged here: the traceback holds the frames, and with them the arrays, of the
        # numerics that ran out. They are freed when this clause ends, before the failure is written.
        result = None
    except Exception as error:
        # The engine reports numerical trouble as an outcome, so anything raised is a
        # bug that running the design again would only repeat.
        logger.exception("design %s: attempt %s raised", claim.design_id, claim.attempt)
        designs.fail(claim, f"{type(error).__name__}: {error}", utc_now())
        return
    if result is None:
        gc.collect()
        logger.error("design %s: attempt %s ran out of memory (cap %s MB)", claim.design_id, claim.attempt, memory_mb)
        designs.fail(claim, out_of_memory(memory_mb), utc_now())
        return
    designs.finish(claim, problem, result, utc_now())
    logger.info("design %s: %s (%s)", claim.design_id, result.outcome.value, result.message)
