"""The worker processes owned by the server, and the supervisor thread that tends them.

Every ``heartbeat_seconds`` the supervisor
1. requeues the design of a worker process that died and starts a new process
   in its place; a worker killed by a signal (the out-of-memory killer's SIGKILL,
   a native library's abort at the memory cap, a crash) fails its design instead,
   since running it again would most likely end the same way,
2. renews the heartbeat of the designs its live workers are running, and
3. requeues designs whose heartbeat is older than ``lease_seconds``: they were
   left ``running`` by a server that is gone (killed, or its machine lost).
A design is requeued at most ``max_attempts`` times before it is marked failed.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import uuid
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from multiprocessing.synchronize import Event as EventType

from service.config import Settings
from service.db.database import Database
from service.db.types import utc_now
from service.jobs.backend import Backend
from service.jobs.worker import worker_main

logger = logging.getLogger(__name__)

BLAS_THREADS = "OPENBLAS_NUM_THREADS"


# Deaths by these signals are a deliberate stop from outside, not the design's doing: its design runs again.
STOP_SIGNALS = frozenset({signal.SIGTERM, signal.SIGINT, signal.SIGHUP})


def killed_by(number: int, memory_mb: int) -> str:
    """Why a worker killed by signal ``number`` stopped (the ``reason`` of its design's failure)."""
    try:
        name = signal.Signals(number).name
    except ValueError:
        name = f"signal {number}"
    if number == signal.SIGKILL:
        cause = "SIGKILL, usually the kernel's out-of-memory killer"
    elif number == signal.SIGABRT:
        cause = (
            "SIGABRT: native code aborted, as the solvers do when an allocation fails at this worker's memory"
            f" budget of {memory_mb} MB (DSE_WORKER_MEMORY_MB)"
        )
    else:
        cause = f"{name}, a crash in native code"
    return f"its worker process was killed by signal {number} ({cause}) while it ran this design"


def worker_blas_threads(settings: Settings, environment: dict[str, str], cores: int) -> int | None:
    """The BLAS threads each worker gets; None keeps the environment's own setting."""
    if settings.worker_blas_threads is not None:
        return settings.worker_blas_threads
    if BLAS_THREADS in environment:
        return None
    return max(1, cores // settings.workers)


@dataclass
class _Slot:
    worker_id: str
    process: BaseProcess
    ready: EventType  # set by the worker once warmed up (service.jobs.worker.warm_up)


class WorkerPool(Backend):
    """Worker processes on this machine, one design each."""

    def __init__(self, settings: Settings, database: Database):
        super().__init__(settings, database)
        # Spawn, not fork: the server has threads (uvicorn, this supervisor) and open
        # database connections, neither of which survives a fork safely.
        self._context = multiprocessing.get_context("spawn")
        self._supervisor_stop = threading.Event()
        self._server_id = uuid.uuid4().hex[:12]
        self._generation = 0
        self._slots: list[_Slot] = []
        self._supervisor: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def size(self) -> int:
        return self.settings.workers

    def alive(self) -> int:
        """Workers alive and warmed up: a design submitted now starts at once on one that is free."""
        with self._lock:
            return sum(slot.process.is_alive() and slot.ready.is_set() for slot in self._slots)

    def start(self) -> None:
        self.reap()
        # A spawned worker inherits the environment and loads numpy (OpenBLAS) afresh; the server's
        # own numpy is loaded already, so only the workers see this.
        threads = worker_blas_threads(self.settings, dict(os.environ), os.cpu_count() or 1)
        if threads is not None:
            os.environ[BLAS_THREADS] = str(threads)
        with self._lock:
            self._slots = [self._spawn(index) for index in range(self.size)]
        self._supervisor = threading.Thread(target=self._supervise, name="dse-supervisor", daemon=True)
        self._supervisor.start()

    def stop(self) -> None:
        """Terminate the workers and requeue what they were running.

        A design restarts from its beginning anyway, so there is nothing to gain by
        letting a worker finish its current SDP; SQLite rolls back a write cut short.
        """
        self._supervisor_stop.set()
        if self._supervisor is not None:
            self._supervisor.join()
        with self._lock:
            slots = list(self._slots)
        for slot in slots:
            slot.process.terminate()
        for slot in slots:
            slot.process.join()
        requeued = self.designs.requeue_abandoned(
            utc_now(), "the server stopped while it ran", worker_ids=[slot.worker_id for slot in slots]
        )
        if requeued:
            logger.info("requeued designs %s on shutdown", requeued)

    def _spawn(self, index: int) -> _Slot:
        self._generation += 1
        worker_id = f"{self._server_id}-{index}-{self._generation}"
        ready = self._context.Event()
        process = self._context.Process(
            target=worker_main,
            args=(
                self.settings.database_url,
                worker_id,
                self.settings.poll_seconds,
                self.settings.worker_memory_mb,
                self.settings.design_budget_mb,
                ready,
            ),
            name=f"dse-worker-{index}",
            daemon=True,
        )
        process.start()
        return _Slot(worker_id, process, ready)

    def _replace_dead_workers(self) -> None:
        with self._lock:
            for index, slot in enumerate(self._slots):
                if slot.process.is_alive():
                    continue
                exitcode = slot.process.exitcode
                max_attempts = self.settings.max_attempts
                if exitcode is not None and exitcode < 0 and -exitcode not in STOP_SIGNALS:
                    reason = killed_by(-exitcode, self.settings.worker_memory_mb)
                    max_attempts = 1  # a design that ends its worker is not run again
                else:
                    reason = f"its worker process exited with code {exitcode}"
                requeued = self.designs.requeue_abandoned(
                    utc_now(), reason, worker_ids=[slot.worker_id], max_attempts=max_attempts
                )
                logger.error("worker %s died (%s); designs %s released", slot.worker_id, reason, requeued)
                self._slots[index] = self._spawn(index)

    def _supervise(self) -> None:
        while not self._supervisor_stop.wait(self.settings.heartbeat_seconds):
            try:
                self._replace_dead_workers()
                with self._lock:
                    live = [slot.worker_id for slot in self._slots if slot.process.is_alive()]
                self.designs.heartbeat(live, utc_now())
                self.reap()
            except Exception:
                # A locked or unreachable database must not end supervision; /ready reports it.
                logger.exception("supervisor round failed")
