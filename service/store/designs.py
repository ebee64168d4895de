"""Designs as the API sees them: submit, read, list, history, cancel."""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass, fields
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dse_engine import Limits, Problem, ProblemDocument, parse_problem
from dse_engine.synthesis import ladder
from service.db.database import Database
from service.db.models import FINISHED, Design, DesignIteration, DesignStatus
from service.jobs.transitions import compare_and_set

# A stored problem passed the limits in force when it was submitted; today's
# limits must not make it unreadable or stop it from running.
ACCEPTED = Limits(**{limit.name: sys.maxsize for limit in fields(Limits)})

# designs.id is an INTEGER column: 32 bits on PostgreSQL. A larger id names no design
# (and would not even bind as a parameter).
MAX_DESIGN_ID = 2**31 - 1


def run_limits(problem: Problem) -> Limits:
    """The limits a stored design runs under: :func:`dse_engine.synthesis.ladder.run_limits` with the accepted ones."""
    return ladder.run_limits(problem.options, Limits(), ACCEPTED)


def accepted_problem(document: dict[str, Any]) -> Problem:
    """The Problem of a stored (already validated) problem document, options included."""
    return parse_problem(document, ACCEPTED)


def stored_problem(design: Design) -> Problem:
    return accepted_problem(design.problem)


class IdempotencyConflict(Exception):
    """The Idempotency-Key was used before with a different body."""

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


UNFINISHED = (DesignStatus.QUEUED.value, DesignStatus.RUNNING.value)


@dataclass(frozen=True)
class Submission:
    design: Design
    created: bool  # False when an earlier request with the same Idempotency-Key made it


def request_hash(document: ProblemDocument) -> str:
    """SHA-256 of the validated document in canonical JSON: equal bodies hash alike
    whatever their key order, spacing or spelled-out defaults."""
    canonical = json.dumps(document.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


def submit(
    database: Database,
    document: ProblemDocument,
    idempotency_key: str | None,
    now: datetime,
    *,
    owner: str | None = None,
    max_unfinished: int | None = None,
) -> Submission:
    """Queue a design for ``owner``, or return the one an earlier request with the same key queued.

    Raises :class:`IdempotencyConflict` when that earlier request had another body or
    another owner, and :class:`QueueFull` when ``owner`` already has ``max_unfinished``
    designs queued or running.
    """
    digest = request_hash(document)
    try:
        with database.writing() as session:
            if idempotency_key is not None:
                existing = _by_key(session, idempotency_key)
                if existing is not None:
                    return _replay(existing, idempotency_key, digest, owner)
            reserve_queue(database, session, owner, 1, max_unfinished)
            design = Design(
                status=DesignStatus.QUEUED.value,
                problem=document.model_dump(mode="json"),
                request_hash=digest,
                idempotency_key=idempotency_key,
                owner=owner,
                attempt=1,
                cancel_requested=False,
                created_at=now,
            )
            session.add(design)
            session.flush()
            return Submission(design, created=True)
    except IntegrityError:
        # Another request with the same key won the race between our read and insert.
        with database.reading() as session:
            existing = _by_key(session, idempotency_key or "")
        if existing is None:
            raise
        return _replay(existing, idempotency_key or "", digest, owner)


def _by_key(session: Session, key: str) -> Design | None:
    return session.scalars(select(Design).where(Design.idempotency_key == key)).first()


def _replay(existing: Design, key: str, digest: str, owner: str | None) -> Submission:
    check_replay(existing, key, digest, owner)
    return Submission(existing, created=False)


def check_replay(existing: Design | Any, key: str, digest: str, owner: str | None) -> None:
    """An Idempotency-Key used before: only the same owner with the same body may replay it."""
    if existing.owner != owner:
        # Another client's key: refuse it without naming that client's design.
        raise IdempotencyConflict(key, None)
    if existing.request_hash != digest:
        raise IdempotencyConflict(key, existing.id)


def reserve_queue(database: Database, session: Session, owner: str | None, adding: int, limit: int | None) -> None:
    """Raise :class:`QueueFull` unless ``owner`` may queue ``adding`` more designs (serialised per owner)."""
    if limit is None:
        return
    database.serialise(session, f"dse-submit-{owner}")
    unfinished = session.scalar(
        select(func.count()).select_from(Design).where(Design.owner == owner, Design.status.in_(UNFINISHED))
    )
    if (unfinished or 0) + adding > limit:
        raise QueueFull(unfinished or 0, limit)


def get(session: Session, design_id: int, owner: str | None = None) -> Design | None:
    """The design, or None; with ``owner``, None also when someone else submitted it."""
    if not 1 <= design_id <= MAX_DESIGN_ID:
        return None
    design = session.get(Design, design_id)
    if design is None or (owner is not None and design.owner != owner):
        return None
    return design


def page(
    session: Session,
    status: DesignStatus | None,
    limit: int,
    offset: int,
    owner: str | None = None,
    outcome: str | None = None,
) -> tuple[list[Design], int]:
    """Designs newest first (only ``owner``'s, ``status`` and ``outcome`` when given), and how many match."""
    conditions = []
    if owner is not None:
        conditions.append(Design.owner == owner)
    if status is not None:
        conditions.append(Design.status == status.value)
    if outcome is not None:
        conditions.append(Design.outcome == outcome)
    query = select(Design).where(*conditions)
    count = select(func.count()).select_from(Design).where(*conditions)
    designs = session.scalars(query.order_by(Design.id.desc()).limit(limit).offset(offset)).all()
    return list(designs), session.scalar(count) or 0


def history(session: Session, design: Design) -> list[DesignIteration]:
    """The iterations of the design's current attempt, in order."""
    return list(
        session.scalars(
            select(DesignIteration)
            .where(DesignIteration.design_id == design.id, DesignIteration.attempt == design.attempt)
            .order_by(DesignIteration.index)
        ).all()
    )


def latest_iteration(session: Session, design: Design) -> DesignIteration | None:
    return session.scalars(
        select(DesignIteration)
        .where(DesignIteration.design_id == design.id, DesignIteration.attempt == design.attempt)
        .order_by(DesignIteration.index.desc())
        .limit(1)
    ).first()


def request_cancel(database: Database, design_id: int, now: datetime, owner: str | None = None) -> Design | None:
    """Cancel a queued design at once; flag a running one, which stops at its next
    iteration. A finished design is returned unchanged; None for an unknown id (or,
    with ``owner``, one that someone else submitted)."""
    if not 1 <= design_id <= MAX_DESIGN_ID:
        return None
    with database.writing() as session:
        # FOR UPDATE: on PostgreSQL a worker must not claim the row between this read and the write.
        design = session.get(Design, design_id, with_for_update=True)
        if design is not None and owner is not None and design.owner != owner:
            return None
        if design is None or DesignStatus(design.status) in FINISHED:
            return design
        changes: dict[str, Any]
        if design.status == DesignStatus.QUEUED:
            changes = {
                "to": DesignStatus.CANCELLED,
                "finished_at": now,
                "message": "Cancelled before it started.",
            }
        else:
            changes = {"cancel_requested": True}
        compare_and_set(
            session,
            design.id,
            expected_status=DesignStatus(design.status),
            expected_attempt=design.attempt,
            **changes,
        )
        session.refresh(design)
        return design
