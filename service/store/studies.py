"""Studies as the API sees them: submit one (its base design and one design per candidate change,
all in one transaction), read its ranked document from its designs, cancel what has not run.

A study's candidates are ordinary queued designs linked to it (``designs.study_id``), so they
spread over every worker, survive a restart like any design, and each has its own
``/designs/{id}``. The study document is rebuilt from them on every read: nothing about a
candidate's outcome is stored twice.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dse_engine import CandidateResult, Problem, ProblemDocument, StudyDocument, apply_change, candidate_changes
from dse_engine.model.document import problem_to_document
from dse_engine.studies.changes import CHANGE
from dse_engine.studies.study import Figures, figures, prepare, study_document
from service.db.database import Database
from service.db.models import FINISHED, Design, DesignStatus, Study
from service.store.designs import (
    MAX_DESIGN_ID,
    accepted_problem,
    check_replay,
    request_cancel,
    request_hash,
    reserve_queue,
)


class TooManyCandidates(Exception):
    def __init__(self, count: int, limit: int):
        super().__init__(count, limit)
        self.count = count
        self.limit = limit


@dataclass(frozen=True)
class StudySubmission:
    study: Study
    created: bool


def _study_hash(document: ProblemDocument, changes: list[Any], objective: str) -> str:
    """SHA-256 of the whole request in canonical JSON, as :func:`request_hash` does for a design."""
    request = {"problem": document.model_dump(mode="json"), "changes": changes, "objective": objective}
    return hashlib.sha256(json.dumps(request, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def submit_study(
    database: Database,
    document: ProblemDocument,
    problem: Problem,
    changes: list[Any],
    objective: str,
    idempotency_key: str | None,
    now: datetime,
    *,
    owner: str | None = None,
    max_unfinished: int | None = None,
    max_candidates: int,
) -> StudySubmission:
    """Queue the study's base design and one design per candidate.

    Raises :class:`~dse_engine.ProblemError` for invalid changes or objective,
    :class:`TooManyCandidates`, :class:`QueueFull` (the candidates count against the
    client's queue) and :class:`IdempotencyConflict`.
    """
    base = prepare(problem, objective)  # type: ignore[arg-type]
    candidates = candidate_changes(base, changes)
    if len(candidates) > max_candidates:
        raise TooManyCandidates(len(candidates), max_candidates)
    documents = [problem_to_document(apply_change(base, change)) for change in candidates]
    base_document = problem_to_document(base)
    digest = _study_hash(document, changes, objective)
    try:
        with database.writing() as session:
            if idempotency_key is not None:
                existing = session.scalars(select(Study).where(Study.idempotency_key == idempotency_key)).first()
                if existing is not None:
                    return _replay(existing, idempotency_key, digest, owner)
            reserve_queue(database, session, owner, len(candidates) + 1, max_unfinished)  # the base design too
            study = Study(
                problem=document.model_dump(mode="json"),
                changes=changes,
                objective=objective,
                total=len(candidates),
                request_hash=digest,
                idempotency_key=idempotency_key,
                owner=owner,
                cancel_requested=False,
                created_at=now,
            )
            session.add(study)
            session.flush()
            rows = [(base_document, None)] + [
                (candidate, change.model_dump(mode="json"))
                for candidate, change in zip(documents, candidates, strict=True)
            ]
            for candidate_document, change in rows:
                session.add(
                    Design(
                        status=DesignStatus.QUEUED.value,
                        problem=candidate_document,
                        request_hash=request_hash(ProblemDocument.model_validate(candidate_document)),
                        owner=owner,
                        attempt=1,
                        cancel_requested=False,
                        created_at=now,
                        study_id=study.id,
                        study_change=change,
                    )
                )
            session.flush()
            return StudySubmission(study, created=True)
    except IntegrityError:
        with database.reading() as session:
            existing = session.scalars(select(Study).where(Study.idempotency_key == (idempotency_key or ""))).first()
        if existing is None:
            raise
        return _replay(existing, idempotency_key or "", digest, owner)


def _replay(existing: Study, key: str, digest: str, owner: str | None) -> StudySubmission:
    check_replay(existing, key, digest, owner)
    return StudySubmission(existing, created=False)


def get(session: Session, study_id: int, owner: str | None = None) -> Study | None:
    if not 1 <= study_id <= MAX_DESIGN_ID:
        return None
    study = session.get(Study, study_id)
    if study is None or (owner is not None and study.owner != owner):
        return None
    return study


def page(session: Session, limit: int, offset: int, owner: str | None = None) -> tuple[list[Study], int]:
    conditions = [] if owner is None else [Study.owner == owner]
    studies = session.scalars(
        select(Study).where(*conditions).order_by(Study.id.desc()).limit(limit).offset(offset)
    ).all()
    return list(studies), session.scalar(select(func.count()).select_from(Study).where(*conditions)) or 0


def study_designs(session: Session, study: Study) -> list[Design]:
    """The base design first, then the candidates in the order of the changes."""
    return list(session.scalars(select(Design).where(Design.study_id == study.id).order_by(Design.id)).all())


def status(study: Study, rows: list[Design]) -> DesignStatus:
    """queued until a design of it starts, running while any is unfinished, then succeeded (or cancelled)."""
    statuses = [DesignStatus(row.status) for row in rows]
    if any(status not in FINISHED for status in statuses):
        untouched = all(
            status is DesignStatus.QUEUED and row.attempt == 1 for status, row in zip(statuses, rows, strict=True)
        )
        return DesignStatus.QUEUED if untouched else DesignStatus.RUNNING
    return DesignStatus.CANCELLED if study.cancel_requested else DesignStatus.SUCCEEDED


def _figures_document(row: Design) -> dict[str, Any]:
    """What the ranking needs of a finished design: its outcome, message and figures (no gains)."""
    return {
        "outcome": row.outcome or "cancelled",
        "message": row.message or row.error or "",
        "verification": row.verification,
        "performance": row.performance,
    }


def answer(session: Session, study: Study) -> tuple[StudyDocument, DesignStatus, list[int]]:
    """The study document from its designs so far, its status, and the ids of candidates that failed."""
    rows = study_designs(session, study)
    base_row, candidates = rows[0], rows[1:]
    base = None
    if DesignStatus(base_row.status) in FINISHED and base_row.status != DesignStatus.FAILED:
        rho, mse = figures(_figures_document(base_row))
        base = Figures(outcome=base_row.outcome or "cancelled", spectral_radius=rho, mse=mse)
    results, failed = [], []
    for row in candidates:
        if DesignStatus(row.status) not in FINISHED:
            continue
        if row.status == DesignStatus.FAILED:
            failed.append(row.id)
            continue
        change = CHANGE.validate_python(row.study_change)
        results.append(CandidateResult.from_document(change, _figures_document(row), design_id=row.id))
    state = status(study, rows)
    ranked = study_document(study.objective, base, results, total=study.total, status=state.value)  # type: ignore[arg-type]
    return ranked, state, failed


def request_cancel_study(database: Database, study: Study, now: datetime) -> None:
    """Mark the study cancelled and cancel each of its unfinished designs (running ones at their next step)."""
    with database.writing() as session:
        session.execute(update(Study).where(Study.id == study.id).values(cancel_requested=True))
    with database.reading() as session:
        unfinished = [row.id for row in study_designs(session, study) if DesignStatus(row.status) not in FINISHED]
    for design_id in unfinished:
        request_cancel(database, design_id, now)


def base_problem(study: Study) -> Problem:
    return accepted_problem(study.problem)
