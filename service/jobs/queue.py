"""The queue's operations on the designs table, each one short write transaction.

A worker claims the oldest queued design, records each iteration while the run
still belongs to it, and finishes it. The server renews the heartbeat of its
workers' designs and requeues those whose worker is gone. Every function that
depends on the time takes ``now`` so that tests can move the clock.

Claims are the one place where two workers could race. On PostgreSQL the claim
selects with ``FOR UPDATE SKIP LOCKED``, so concurrent claimers (in several
service processes, on several machines) each lock a different queued row; on
SQLite that clause compiles to nothing, and the write transaction's
``BEGIN IMMEDIATE`` (:class:`~service.db.database.Database`) serialises claimers.
Every write of a run is fenced by (status, attempt, worker id).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from dse_engine import DesignResult, IterationRecord, Outcome, Problem
from service.db.database import Database
from service.db.models import Design, DesignStatus
from service.jobs.transitions import compare_and_set, read_fenced
from service.store.gains import gain_rows
from service.store.results import iteration_row, result_columns


@dataclass(frozen=True)
class Claim:
    """A design taken by one worker for one attempt."""

    design_id: int
    attempt: int
    document: dict[str, Any]  # the problem document, options included
    worker_id: str  # who runs it: fences every write of the run

    def fence(self) -> dict[str, Any]:
        """The compare-and-set arguments that hold while the run is still this claim's."""
        return {
            "expected_status": DesignStatus.RUNNING,
            "expected_attempt": self.attempt,
            "expected_worker_id": self.worker_id,
        }


def claim_next_design(database: Database, worker_id: str, now: datetime) -> Claim | None:
    """Move the oldest queued design to ``running`` for ``worker_id``; None when none waits."""
    with database.reading() as session:
        # A cheap read first: idle workers poll, and BEGIN IMMEDIATE would take the write lock.
        if session.scalar(select(Design.id).where(Design.status == DesignStatus.QUEUED).limit(1)) is None:
            return None
    with database.writing() as session:
        design = session.scalars(
            select(Design)
            .where(Design.status == DesignStatus.QUEUED)
            .order_by(Design.id)
            .limit(1)
            .with_for_update(skip_locked=True)
        ).first()
        if design is None:
            return None
        compare_and_set(
            session,
            design.id,
            expected_status=DesignStatus.QUEUED,
            expected_attempt=design.attempt,
            to=DesignStatus.RUNNING,
            worker_id=worker_id,
            heartbeat_at=now,
            started_at=now,
            iterations=0,
        )
        return Claim(design.id, design.attempt, design.problem, worker_id)


def hand_over(database: Database, claim: Claim, worker_id: str, now: datetime) -> Claim:
    """Give a claimed run to the process that executes it, under a new ``worker_id``.

    The Dask backend claims with a dispatch token and the task takes the run over
    when it starts. A second execution of the same task (Dask reschedules a task
    whose worker died) finds the token gone and raises :class:`TransitionError`.
    """
    with database.writing() as session:
        compare_and_set(session, claim.design_id, **claim.fence(), worker_id=worker_id, heartbeat_at=now)
    return Claim(claim.design_id, claim.attempt, claim.document, worker_id)


def record_iteration(database: Database, claim: Claim, record: IterationRecord, now: datetime) -> None:
    """Append one history row; raises :class:`TransitionError` once the run is no longer ours."""
    with database.writing() as session:
        compare_and_set(session, claim.design_id, **claim.fence(), iterations=record.index)
        session.add(iteration_row(claim.design_id, claim.attempt, record, now))


def cancel_requested(database: Database, claim: Claim) -> bool:
    """Whether the caller asked to stop.

    Raises :class:`TransitionError` once the run is no longer ours.
    """
    with database.reading() as session:
        return bool(read_fenced(session, Design.cancel_requested, claim.design_id, **claim.fence()))


def finish(database: Database, claim: Claim, problem: Problem, result: DesignResult, now: datetime) -> None:
    """Store the result (and the gains, when feasible) and end the run."""
    cancelled = result.outcome is Outcome.CANCELLED
    with database.writing() as session:
        compare_and_set(
            session,
            claim.design_id,
            **claim.fence(),
            to=DesignStatus.CANCELLED if cancelled else DesignStatus.SUCCEEDED,
            finished_at=now,
            **result_columns(result),
        )
        gains = result.numeric_gains(problem)
        if gains is not None:
            session.add_all(gain_rows(claim.design_id, problem, gains))


def fail(database: Database, claim: Claim, error: str, now: datetime) -> None:
    with database.writing() as session:
        compare_and_set(
            session,
            claim.design_id,
            **claim.fence(),
            to=DesignStatus.FAILED,
            finished_at=now,
            error=error,
        )


def heartbeat(database: Database, worker_ids: Collection[str], now: datetime) -> None:
    """Renew the lease of the designs that live workers are running."""
    if not worker_ids:
        return
    with database.writing() as session:
        session.execute(
            update(Design)
            .where(Design.status == DesignStatus.RUNNING, Design.worker_id.in_(list(worker_ids)))
            .values(heartbeat_at=now)
        )


def requeue_abandoned(
    database: Database,
    now: datetime,
    reason: str,
    *,
    stale_after: timedelta | None = None,
    worker_ids: Collection[str] = (),
    max_attempts: int | None = None,
) -> list[int]:
    """Requeue running designs whose worker is gone; return their ids.

    A design is abandoned when its heartbeat is older than ``stale_after`` or its
    worker is one of ``worker_ids``. It is queued again as attempt + 1, unless
    ``max_attempts`` runs have been abandoned already (it fails, with ``reason``)
    or a cancel was requested (it ends cancelled).
    """
    conditions = []
    if stale_after is not None:
        conditions.append(Design.heartbeat_at < now - stale_after)
    if worker_ids:
        conditions.append(Design.worker_id.in_(list(worker_ids)))
    if not conditions:
        return []
    with database.writing() as session:
        # SKIP LOCKED: another service process reaping at the same moment takes the other rows.
        designs = session.scalars(
            select(Design)
            .where(Design.status == DesignStatus.RUNNING, or_(*conditions))
            .with_for_update(skip_locked=True)
        ).all()
        for design in designs:
            _release(session, design, now, reason, max_attempts)
        return [design.id for design in designs]


def requeue_expired(database: Database, now: datetime, lease_seconds: float, max_attempts: int) -> list[int]:
    """Requeue (or fail) running designs whose lease has not been renewed for ``lease_seconds``."""
    return requeue_abandoned(
        database,
        now,
        f"its heartbeat stopped for more than {lease_seconds:g} s",
        stale_after=timedelta(seconds=lease_seconds),
        max_attempts=max_attempts,
    )


def _release(session: Session, design: Design, now: datetime, reason: str, max_attempts: int | None) -> None:
    values: dict[str, Any]
    if design.cancel_requested:
        values = {
            "to": DesignStatus.CANCELLED,
            "finished_at": now,
            "message": f"Cancelled; its run had stopped: {reason}.",
        }
    elif max_attempts is not None and design.attempt >= max_attempts:
        values = {
            "to": DesignStatus.FAILED,
            "finished_at": now,
            "error": f"Gave up after {design.attempt} attempt(s); the last one stopped: {reason}.",
        }
    else:
        values = {
            "to": DesignStatus.QUEUED,
            "attempt": design.attempt + 1,
            "worker_id": None,
            "heartbeat_at": None,
            "iterations": None,
            "error": f"Attempt {design.attempt} stopped ({reason}); queued again.",
        }
    compare_and_set(
        session,
        design.id,
        expected_status=DesignStatus.RUNNING,
        expected_attempt=design.attempt,
        **values,
    )
