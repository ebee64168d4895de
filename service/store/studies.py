"""Studies as the API sees them: submit one (its base design and one design per candidate change,
all in one transaction), read its ranked document from its designs, cancel what has not run.

A study's candidates are ordinary queued designs linked to it (``designs.study_id``), so they
spread over every worker, survive a restart like any design, and each has its own
``/designs/{id}``. The study document is rebuilt from them on every read: nothing about a
candidate's outcome is stored twice.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dse_engine import (
    CandidateResult,
    Outcome,
    Problem,
    ProblemDocument,
    StudyDocument,
    apply_change,
    candidate_changes,
)
from dse_engine.model.document import problem_to_document
from dse_engine.studies.changes import CHANGE, Change
from dse_engine.studies.study import Figures, Floors, floors, has_link_loss, prepare, study_document
from service.db.models import Design, Study
from service.status import Status
from service.store.problems import accepted_problem
from service.store.repository import MAX_DESIGN_ID, DesignRepository, canonical_hash, check_replay


class TooManyCandidates(Exception):
    def __init__(self, count: int, limit: int):
        super().__init__(count, limit)
        self.count = count
        self.limit = limit


@dataclass(frozen=True)
class StudySubmission:
    study: Study
    created: bool


def submit_study(
    repository: DesignRepository,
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
    digest = canonical_hash({"problem": document.model_dump(mode="json"), "changes": changes, "objective": objective})
    try:
        with repository.database.writing() as session:
            if idempotency_key is not None:
                existing = session.scalars(select(Study).where(Study.idempotency_key == idempotency_key)).first()
                if existing is not None:
                    return _replay(existing, idempotency_key, digest, owner)
            repository.reserve_queue(session, owner, len(candidates) + 1, max_unfinished)  # the base design too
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
                repository.add_queued(session, candidate_document, owner, now, study_id=study.id, change=change)
            session.flush()
            return StudySubmission(study, created=True)
    except IntegrityError:
        with repository.database.reading() as session:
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


def status(study: Study, rows: list[Design]) -> Status:
    """queued until a design of it starts, running while any is unfinished, then succeeded (or cancelled)."""
    statuses = [Status(row.status) for row in rows]
    if not all(status.is_final() for status in statuses):
        untouched = all(
            status is Status.QUEUED and row.attempt == 1 for status, row in zip(statuses, rows, strict=True)
        )
        return Status.QUEUED if untouched else Status.RUNNING
    return Status.CANCELLED if study.cancel_requested else Status.SUCCEEDED


def _figures_document(row: Design) -> dict[str, Any]:
    """What the ranking needs of a finished design: its outcome, message and figures (no gains)."""
    return {
        "outcome": row.outcome or Outcome.CANCELLED.value,
        "message": row.message or row.error or "",
        "verification": row.verification,
        "performance": row.performance,
    }


MAX_CACHED_FLOORS = 4096  # candidates' floors kept between reads; each is a few numbers per node
_floors_cache: OrderedDict[tuple[str, str], Floors] = OrderedDict()
_floors_lock = threading.Lock()


def _cached_floors(study: Study, change: Change | None, problem: Callable[[], Problem]) -> Floors:
    """The floors of the study's problem (``change`` None) or of a candidate, computed once per process.

    They depend on the problem and the change alone, and a study's document is rebuilt on every read.
    The key is the request's hash (its problem among it) and the change, not database ids, which
    another database served by the same process may repeat.
    """
    key = (study.request_hash, "" if change is None else change.model_dump_json())
    with _floors_lock:
        if key in _floors_cache:
            _floors_cache.move_to_end(key)
            return _floors_cache[key]
    value = floors(problem())
    with _floors_lock:
        _floors_cache[key] = value
        while len(_floors_cache) > MAX_CACHED_FLOORS:
            _floors_cache.popitem(last=False)
    return value


def answer(session: Session, study: Study) -> tuple[StudyDocument, Status, list[int]]:
    """The study document from its designs so far, its status, and the ids of candidates that failed.

    The floors are computed here from the study's problem and each change, as a local study
    computes them: a candidate the analysis refuses, or whose design finds no gains, still has them.
    """
    rows = DesignRepository.of_study(session, study.id)
    base_row, candidates = rows[0], rows[1:]
    problem = base_problem(study)
    base = None
    if Status(base_row.status).is_final() and base_row.status != Status.FAILED:
        base_floors = _cached_floors(study, None, lambda: problem)
        base = Figures.read(_figures_document(base_row), base_floors)
    results, failed = [], []
    for row in candidates:
        if not Status(row.status).is_final():
            continue
        if row.status == Status.FAILED:
            failed.append(row.id)
            continue
        change = CHANGE.validate_python(row.study_change)
        candidate_floors = _cached_floors(study, change, lambda change=change: apply_change(problem, change))
        results.append(
            CandidateResult.from_document(change, _figures_document(row), candidate_floors, design_id=row.id)
        )
    state = status(study, rows)
    ranked = study_document(
        study.objective,  # type: ignore[arg-type]
        base,
        results,
        total=study.total,
        status=state.value,  # type: ignore[arg-type]
        lossy=has_link_loss(problem),
    )
    return ranked, state, failed


def request_cancel_study(repository: DesignRepository, study: Study, now: datetime) -> None:
    """Mark the study cancelled and cancel each of its unfinished designs (running ones at their next step)."""
    with repository.database.writing() as session:
        session.execute(update(Study).where(Study.id == study.id).values(cancel_requested=True))
    with repository.database.reading() as session:
        designs = repository.of_study(session, study.id)
    for design in designs:
        if not Status(design.status).is_final():
            repository.request_cancel(design.id, now)


def base_problem(study: Study) -> Problem:
    return accepted_problem(study.problem)
