"""The one owner of the design tables (``designs``, ``design_iterations``, ``gain_matrices``): :class:`DesignStore`.

Like procrastinate's ``JobManager``, every statement on them is here: the API submits,
reads, pages and cancels; a worker claims, records each iteration, finishes or fails;
the server renews heartbeats and requeues what a lost worker left. Each public method is
one transaction and returns records; :class:`~service.store.studies.StudyStore` adds a
study's designs and cancels them through the same statements, in its own transactions.

A status changes only by a compare-and-set on (status, attempt), consulting
:data:`service.status.ALLOWED`: when no row is in the expected state the change raises
:class:`TransitionError` instead of silently doing nothing, so a late worker can never
reopen a finished design or overwrite a newer run. Claims are the one place where two
workers could race: on PostgreSQL they select ``FOR UPDATE SKIP LOCKED``; on SQLite
that clause compiles to nothing and the write transaction's ``BEGIN IMMEDIATE``
(:class:`~service.db.database.Database`) serialises claimers. Every function that
depends on the time takes ``now`` so that tests can move the clock.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Collection
from dataclasses import dataclass, replace
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import ColumnElement, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dse_engine import DesignLimits, DesignResult, Gains, IterationRecord, Outcome, Problem, ProblemDocument
from service.db.models import Design, DesignIteration, GainMatrix
from service.status import ALLOWED, UNFINISHED, Status
from service.store import rows
from service.store import webhooks as outbox
from service.store.base import Store
from service.store.gains import gain_rows, gains_from_rows
from service.store.problems import limits_document, stored_problem
from service.store.records import DesignRecord, RecordedIteration


class TransitionError(RuntimeError):
    """The design was not in the state a transition expected."""


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different body (or by another owner)."""

    def __init__(self, key: str, design_id: int | None):
        super().__init__(key, design_id)
        self.key = key
        self.design_id = design_id


class QueueFull(Exception):
    """The client has as many unfinished designs as it may have."""

    def __init__(self, unfinished: int, limit: int):
        super().__init__(unfinished, limit)
        self.unfinished = unfinished
        self.limit = limit


@dataclass(frozen=True)
class Submission:
    design: DesignRecord
    created: bool  # False when an earlier request with the same Idempotency-Key made it


@dataclass(frozen=True)
class Claim:
    """A design taken by one worker for one attempt."""

    design_id: int
    attempt: int
    document: dict[str, Any]  # the problem document, options included
    worker_id: str  # who runs it: fences every write of the run
    limits: dict[str, int] | None  # the server's limits at submission (service.store.problems.run_limits)

    def fence(self) -> dict[str, Any]:
        """The compare-and-set arguments that hold while the run is still this claim's."""
        return {
            "expected_status": Status.RUNNING,
            "expected_attempt": self.attempt,
            "expected_worker_id": self.worker_id,
        }


def canonical_hash(request: Any) -> str:
    """SHA-256 of a request in canonical JSON: equal bodies hash alike whatever their key order or spacing."""
    return hashlib.sha256(json.dumps(request, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def request_hash(document: ProblemDocument) -> str:
    """The hash of a validated problem document (spelled-out defaults hash as left out)."""
    return canonical_hash(document.model_dump(mode="json"))


def check_replay(existing: Any, key: str, digest: str, owner: str | None) -> None:
    """An Idempotency-Key used before (by a design or a study): only its owner may replay it, with the same body."""
    if existing.owner != owner:
        # Another client's key: refuse it without naming that client's design.
        raise IdempotencyConflict(key, None)
    if existing.request_hash != digest:
        raise IdempotencyConflict(key, existing.id)


def _fence(
    design_id: int, expected_status: Status, expected_attempt: int, expected_worker_id: str | None = None
) -> list[ColumnElement[bool]]:
    """The conditions under which a design is still in the expected state (and, with a worker id, run)."""
    conditions = [Design.id == design_id, Design.status == expected_status.value, Design.attempt == expected_attempt]
    if expected_worker_id is not None:
        conditions.append(Design.worker_id == expected_worker_id)
    return conditions


def compare_and_set(
    session: Session,
    design_id: int,
    *,
    expected_status: Status,
    expected_attempt: int,
    expected_worker_id: str | None = None,
    to: Status | None = None,
    **values: Any,
) -> None:
    """UPDATE designs SET ... WHERE id = :id AND status = :expected AND attempt = :expected.

    ``expected_worker_id``, when given, also fences on the run's owner: two executions
    of one attempt (a Dask task rescheduled after its worker died) never both write.
    ``to`` is the new status (``None`` keeps it); ``values`` are further columns,
    ``attempt`` among them when a run is requeued. A change :data:`ALLOWED` does not
    list is a bug in the caller and raises ``ValueError`` before anything is written.
    A change to a final status (which sets ``finished_at``) also writes the design's
    webhook messages (:func:`service.store.webhooks.enqueue_final`).
    """
    target = to or expected_status
    if target not in ALLOWED[expected_status]:
        raise ValueError(f"a design that is {expected_status.value} cannot become {target.value}")
    if to is not None:
        values["status"] = to.value
    conditions = _fence(design_id, expected_status, expected_attempt, expected_worker_id)
    result = session.execute(
        update(Design).where(*conditions).values(**values).execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:
        raise TransitionError(
            f"design {design_id} is no longer {expected_status.value} in attempt"
            f" {expected_attempt}; the change to {target.value} was not made"
        )
    if target.is_final():
        # In the same transaction: a design's webhook messages exist exactly when it has ended.
        outbox.enqueue_final(session, design_id, values["finished_at"])


class DesignStore(Store):
    """Every statement on the design tables; what it reads is only its caller's designs."""

    # Submitting

    def submit(
        self,
        document: ProblemDocument,
        idempotency_key: str | None,
        now: datetime,
        *,
        limits: DesignLimits,
        max_unfinished: int | None = None,
    ) -> Submission:
        """Queue a design for the caller, to run under ``limits`` (the server's, which accepted it), or return
        the one an earlier request with the same key queued.

        Raises :class:`IdempotencyConflict` when that earlier request had another body or
        another owner, and :class:`QueueFull` when the caller already has ``max_unfinished``
        designs queued or running.
        """
        digest = request_hash(document)
        try:
            with self._writing() as session:
                if idempotency_key is not None and (earlier := self._replay(session, idempotency_key, digest)):
                    return earlier
                self._reserve_queue(session, 1, max_unfinished)
                design = self._add_queued(
                    session,
                    document.model_dump(mode="json"),
                    limits,
                    now,
                    digest=digest,
                    idempotency_key=idempotency_key,
                )
                session.flush()
                return Submission(DesignRecord.from_row(design), created=True)
        except IntegrityError:
            # Another request with the same key won the race between our read and insert.
            with self._reading() as session:
                if (earlier := self._replay(session, idempotency_key or "", digest)) is None:
                    raise
                return earlier

    def _replay(self, session: Session, key: str, digest: str) -> Submission | None:
        """The design an earlier request with Idempotency-Key ``key`` queued, if any (:func:`check_replay`)."""
        existing = session.scalars(select(Design).where(Design.idempotency_key == key)).first()
        if existing is None:
            return None
        check_replay(existing, key, digest, self.caller.owner)
        return Submission(DesignRecord.from_row(existing), created=False)

    def _add_queued(
        self,
        session: Session,
        document: dict[str, Any],
        limits: DesignLimits,
        now: datetime,
        *,
        digest: str | None = None,
        idempotency_key: str | None = None,
        study_id: int | None = None,
        change: dict[str, Any] | None = None,
    ) -> Design:
        """Add the caller's queued design of ``document`` (a dumped ProblemDocument) to ``session``'s transaction."""
        design = Design(
            status=Status.QUEUED.value,
            problem=document,
            limits=limits_document(limits),
            request_hash=digest or request_hash(ProblemDocument.model_validate(document)),
            idempotency_key=idempotency_key,
            owner=self.caller.owner,
            attempt=1,
            cancel_requested=False,
            created_at=now,
            study_id=study_id,
            study_change=change,
        )
        session.add(design)
        return design

    def _reserve_queue(self, session: Session, adding: int, limit: int | None) -> None:
        """Raise :class:`QueueFull` unless the caller may queue ``adding`` more designs (serialised per owner)."""
        if limit is None:
            return
        owner = self.caller.owner
        self._serialise(session, f"dse-submit-{owner}")
        unfinished = session.scalar(
            select(func.count()).select_from(Design).where(Design.owner == owner, Design.status.in_(UNFINISHED))
        )
        if (unfinished or 0) + adding > limit:
            raise QueueFull(unfinished or 0, limit)

    # Reading

    def get(self, design_id: int) -> DesignRecord | None:
        """The design, or None; None also when someone else submitted it and the caller does not see all."""
        with self._reading() as session:
            design = self._row(session, Design, design_id)
            return None if design is None else DesignRecord.from_row(design)

    def polled(self, design_id: int) -> tuple[DesignRecord, RecordedIteration | None] | None:
        """The design and the latest history row of its current attempt, read in one snapshot; None as :meth:`get`."""
        with self._reading() as session:
            design = self._row(session, Design, design_id)
            if design is None:
                return None
            return DesignRecord.from_row(design), self._latest(session, design.id, design.attempt)

    def latest(self, design: DesignRecord) -> RecordedIteration | None:
        """The latest history row of the design's current attempt."""
        with self._reading() as session:
            return self._latest(session, design.id, design.attempt)

    @staticmethod
    def _latest(session: Session, design_id: int, attempt: int) -> RecordedIteration | None:
        query = (
            select(DesignIteration)
            .where(DesignIteration.design_id == design_id, DesignIteration.attempt == attempt)
            .order_by(DesignIteration.index.desc())
            .limit(1)
        )
        row = session.scalars(query).first()
        return None if row is None else RecordedIteration.from_row(row)

    def history(self, design_id: int) -> tuple[DesignRecord, list[RecordedIteration]] | None:
        """The design and the history of its current attempt, in order; None as :meth:`get`.

        The design row is read first: the history read after it holds at least the rows it implies.
        """
        with self._reading() as session:
            design = self._row(session, Design, design_id)
            if design is None:
                return None
            return DesignRecord.from_row(design), self._history(session, design.id, design.attempt)

    @staticmethod
    def _history(session: Session, design_id: int, attempt: int) -> list[RecordedIteration]:
        query = (
            select(DesignIteration)
            .where(DesignIteration.design_id == design_id, DesignIteration.attempt == attempt)
            .order_by(DesignIteration.index)
        )
        return [RecordedIteration.from_row(row) for row in session.scalars(query).all()]

    def page(
        self,
        status: Status | None,
        limit: int,
        offset: int,
        outcome: str | None = None,
        *,
        idempotency_key: str | None = None,
        study_id: int | None = None,
        created_after: datetime | None = None,
        created_before: datetime | None = None,
        objective: str | None = None,
    ) -> tuple[list[DesignRecord], int]:
        """The caller's designs newest first, and how many match: of each filter given the designs that
        pass it (``created_after`` and ``created_before`` exclusive, aware times; ``objective`` the stored
        problem's ``options.objective``)."""
        conditions = []
        if (owner := self.caller.only_own) is not None:
            conditions.append(Design.owner == owner)
        if status is not None:
            conditions.append(Design.status == status.value)
        if outcome is not None:
            conditions.append(Design.outcome == outcome)
        if idempotency_key is not None:
            conditions.append(Design.idempotency_key == idempotency_key)
        if study_id is not None:
            conditions.append(Design.study_id == study_id)
        if created_after is not None:
            conditions.append(Design.created_at > created_after)
        if created_before is not None:
            conditions.append(Design.created_at < created_before)
        if objective is not None:
            conditions.append(Design.problem[("options", "objective")].as_string() == objective)
        query = select(Design).where(*conditions).order_by(Design.id.desc()).limit(limit).offset(offset)
        count = select(func.count()).select_from(Design).where(*conditions)
        with self._reading() as session:
            designs = [DesignRecord.from_row(row) for row in session.scalars(query).all()]
            return designs, session.scalar(count) or 0

    @staticmethod
    def _of_study(session: Session, study_id: int) -> list[DesignRecord]:
        """A study's designs: the base design first, then the candidates in the order of the changes."""
        query = select(Design).where(Design.study_id == study_id).order_by(Design.id)
        return [DesignRecord.from_row(row) for row in session.scalars(query).all()]

    def gains(self, design: DesignRecord, problem: Problem) -> Gains | None:
        """The stored gains of a feasible design of the caller's, bit for bit; None when it has none."""
        query = (
            select(GainMatrix)
            .join(Design, Design.id == GainMatrix.design_id)
            .where(GainMatrix.design_id == design.id, *self._mine())
            .order_by(GainMatrix.position)
        )
        with self._reading() as session:
            return gains_from_rows(session.scalars(query).all(), problem)

    def _mine(self) -> list[ColumnElement[bool]]:
        return [] if (owner := self.caller.only_own) is None else [Design.owner == owner]

    def result(self, design: DesignRecord) -> DesignResult | None:
        """The stored result of a design that has one (succeeded or cancelled); None otherwise."""
        if design.status not in rows.HAS_RESULT:
            return None
        with self._reading() as session:
            history = self._history(session, design.id, design.attempt)
        gains = None
        if design.outcome == Outcome.FEASIBLE.value:
            problem = stored_problem(design)
            numeric = self.gains(design, problem)
            if numeric is None:
                raise RuntimeError(f"design {design.id} is feasible but its gains are missing from the database")
            gains = numeric.to_document(problem)
        return rows.stored_result(design, history, gains)

    # Cancelling

    def request_cancel(self, design_id: int, now: datetime) -> DesignRecord | None:
        """Cancel a queued design at once; flag a running one, which stops at its next
        iteration. A finished design is returned unchanged; None for an unknown id (or
        one that someone else submitted)."""
        with self._writing() as session:
            return self._cancel(session, design_id, now)

    def _cancel(self, session: Session, design_id: int, now: datetime) -> DesignRecord | None:
        # FOR UPDATE: on PostgreSQL a worker must not claim the row between this read and the write.
        design = self._row(session, Design, design_id, for_update=True)
        if design is None or Status(design.status).is_final():
            return None if design is None else DesignRecord.from_row(design)
        changes: dict[str, Any] = {"cancel_requested": True}
        if design.status == Status.QUEUED:
            changes = {"to": Status.CANCELLED, "finished_at": now, "message": "Cancelled before it started."}
        status = Status(design.status)
        compare_and_set(session, design.id, expected_status=status, expected_attempt=design.attempt, **changes)
        session.refresh(design)
        return DesignRecord.from_row(design)

    # Running

    def claim_next(self, worker_id: str, now: datetime) -> Claim | None:
        """Move the oldest queued design to ``running`` for ``worker_id``; None when none waits."""
        with self._reading() as session:
            # A cheap read first: idle workers poll, and BEGIN IMMEDIATE would take the write lock.
            if session.scalar(select(Design.id).where(Design.status == Status.QUEUED).limit(1)) is None:
                return None
        with self._writing() as session:
            design = session.scalars(
                select(Design)
                .where(Design.status == Status.QUEUED)
                .order_by(Design.id)
                .limit(1)
                .with_for_update(skip_locked=True)
            ).first()
            if design is None:
                return None
            compare_and_set(
                session,
                design.id,
                expected_status=Status.QUEUED,
                expected_attempt=design.attempt,
                to=Status.RUNNING,
                worker_id=worker_id,
                heartbeat_at=now,
                started_at=now,
                iterations=0,
            )
            return Claim(design.id, design.attempt, design.problem, worker_id, design.limits)

    def hand_over(self, claim: Claim, worker_id: str, now: datetime) -> Claim:
        """Give a claimed run to the process that executes it, under a new ``worker_id``.

        The Dask backend claims with a dispatch token and the task takes the run over
        when it starts. A second execution of the same task (Dask reschedules a task
        whose worker died) finds the token gone and raises :class:`TransitionError`.
        """
        with self._writing() as session:
            compare_and_set(session, claim.design_id, **claim.fence(), worker_id=worker_id, heartbeat_at=now)
        return replace(claim, worker_id=worker_id)

    def record(self, claim: Claim, record: IterationRecord, now: datetime) -> None:
        """Append one history row; raises :class:`TransitionError` once the run is no longer ours."""
        with self._writing() as session:
            compare_and_set(session, claim.design_id, **claim.fence(), iterations=record.index)
            session.add(rows.iteration_row(claim.design_id, claim.attempt, record, now))

    def cancel_requested(self, claim: Claim) -> bool:
        """Whether the caller asked to stop; raises :class:`TransitionError` once the run is no longer ours."""
        with self._reading() as session:
            query = select(Design.cancel_requested).where(*_fence(claim.design_id, **claim.fence()))
            row = session.execute(query).first()
        if row is None:
            raise TransitionError(f"design {claim.design_id} is no longer running")
        return bool(row[0])

    def finish(self, claim: Claim, problem: Problem, result: DesignResult, now: datetime) -> None:
        """Store the result (and the gains, when feasible) and end the run."""
        ended = Status.CANCELLED if result.outcome is Outcome.CANCELLED else Status.SUCCEEDED
        with self._writing() as session:
            values = rows.result_columns(result)
            compare_and_set(session, claim.design_id, **claim.fence(), to=ended, finished_at=now, **values)
            gains = result.numeric_gains(problem)
            if gains is not None:
                session.add_all(gain_rows(claim.design_id, problem, gains))

    def fail(self, claim: Claim, error: str, now: datetime) -> None:
        with self._writing() as session:
            compare_and_set(session, claim.design_id, **claim.fence(), to=Status.FAILED, finished_at=now, error=error)

    # Leases

    def heartbeat(self, worker_ids: Collection[str], now: datetime) -> None:
        """Renew the lease of the designs that live workers are running."""
        if not worker_ids:
            return
        with self._writing() as session:
            session.execute(
                update(Design)
                .where(Design.status == Status.RUNNING, Design.worker_id.in_(list(worker_ids)))
                .values(heartbeat_at=now)
            )

    def requeue_abandoned(
        self,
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
        with self._writing() as session:
            # SKIP LOCKED: another service process reaping at the same moment takes the other rows.
            designs = session.scalars(
                select(Design)
                .where(Design.status == Status.RUNNING, or_(*conditions))
                .with_for_update(skip_locked=True)
            ).all()
            for design in designs:
                values = _release(design, now, reason, max_attempts)
                compare_and_set(
                    session, design.id, expected_status=Status.RUNNING, expected_attempt=design.attempt, **values
                )
            return [design.id for design in designs]

    def requeue_expired(self, now: datetime, lease_seconds: float, max_attempts: int) -> list[int]:
        """Requeue (or fail) running designs whose lease has not been renewed for ``lease_seconds``."""
        return self.requeue_abandoned(
            now,
            f"its heartbeat stopped for more than {lease_seconds:g} s",
            stale_after=timedelta(seconds=lease_seconds),
            max_attempts=max_attempts,
        )


def _release(design: Design, now: datetime, reason: str, max_attempts: int | None) -> dict[str, Any]:
    """The change that ends an abandoned run: cancelled, failed after ``max_attempts``, or queued again."""
    if design.cancel_requested:
        return {"to": Status.CANCELLED, "finished_at": now, "message": f"Cancelled; its run had stopped: {reason}."}
    if max_attempts is not None and design.attempt >= max_attempts:
        error = f"Gave up after {design.attempt} attempt(s); the last one stopped: {reason}."
        return {"to": Status.FAILED, "finished_at": now, "error": error}
    return {
        "to": Status.QUEUED,
        "attempt": design.attempt + 1,
        "worker_id": None,
        "heartbeat_at": None,
        "iterations": None,
        "error": f"Attempt {design.attempt} stopped ({reason}); queued again.",
    }
