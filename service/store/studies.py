"""The one owner of the ``studies`` table: :class:`StudyStore`.

A study's candidates are ordinary queued designs linked to it (``designs.study_id``), so they
spread over every worker, survive a restart like any design, and each has its own
``/designs/{id}``; they are added and cancelled through :class:`~service.store.repository.DesignStore`'s
statements. A study is read with its designs, from which its status follows
(:func:`~service.store.records.study_status`): nothing about a candidate's outcome is stored twice.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from dse_engine import DesignLimits
from service.db.models import Study
from service.store.base import Store
from service.store.records import StudyRecord
from service.store.repository import DesignStore, canonical_hash, check_replay


@dataclass(frozen=True)
class NewStudy:
    """A study request as it is stored: the request's problem, changes and objective, and its designs' documents."""

    problem: dict[str, Any]  # the request's problem document, as dumped
    changes: list[Any]  # the request's changes, as sent
    objective: str
    base: dict[str, Any]  # the problem document of the base design
    candidates: tuple[tuple[dict[str, Any], dict[str, Any]], ...]  # each candidate's problem document and change

    @property
    def request_hash(self) -> str:
        return canonical_hash({"problem": self.problem, "changes": self.changes, "objective": self.objective})


@dataclass(frozen=True)
class StudySubmission:
    study: StudyRecord
    created: bool  # False when an earlier request with the same Idempotency-Key made it


class StudyStore(Store):
    """Every statement on the studies table; what it reads is only its caller's studies."""

    @property
    def _designs(self) -> DesignStore:
        return DesignStore(self._database, self.caller)

    def submit(
        self,
        study: NewStudy,
        idempotency_key: str | None,
        now: datetime,
        *,
        limits: DesignLimits,
        max_unfinished: int | None = None,
    ) -> StudySubmission:
        """Queue the study's base design and one design per candidate, all in one transaction, to run under
        ``limits``; or return the study an earlier request with the same key made.

        Raises :class:`~service.store.repository.QueueFull` (the candidates count against the caller's
        queue) and :class:`~service.store.repository.IdempotencyConflict`.
        """
        digest, owner = study.request_hash, self.caller.owner
        try:
            with self._writing() as session:
                if idempotency_key is not None and (earlier := self._replay(session, idempotency_key, digest)):
                    return earlier
                designs = self._designs
                designs._reserve_queue(session, len(study.candidates) + 1, max_unfinished)  # the base design too
                row = Study(
                    problem=study.problem,
                    changes=study.changes,
                    objective=study.objective,
                    total=len(study.candidates),
                    request_hash=digest,
                    idempotency_key=idempotency_key,
                    owner=owner,
                    cancel_requested=False,
                    created_at=now,
                )
                session.add(row)
                session.flush()
                for document, change in [(study.base, None), *study.candidates]:
                    designs._add_queued(session, document, limits, now, study_id=row.id, change=change)
                session.flush()
                return StudySubmission(self._record(session, row), created=True)
        except IntegrityError:
            # Another request with the same key won the race between our read and insert.
            with self._reading() as session:
                if (earlier := self._replay(session, idempotency_key or "", digest)) is None:
                    raise
                return earlier

    def _replay(self, session: Session, key: str, digest: str) -> StudySubmission | None:
        """The study an earlier request with Idempotency-Key ``key`` made, if any (:func:`check_replay`)."""
        existing = session.scalars(select(Study).where(Study.idempotency_key == key)).first()
        if existing is None:
            return None
        check_replay(existing, key, digest, self.caller.owner)
        return StudySubmission(self._record(session, existing), created=False)

    @staticmethod
    def _record(session: Session, study: Study) -> StudyRecord:
        return StudyRecord.from_row(study, DesignStore._of_study(session, study.id))

    def get(self, study_id: int) -> StudyRecord | None:
        """The study with its designs, or None; None also when someone else submitted it."""
        with self._reading() as session:
            study = self._row(session, Study, study_id)
            return None if study is None else self._record(session, study)

    def page(self, limit: int, offset: int) -> tuple[list[StudyRecord], int]:
        """The caller's studies newest first, each with its designs, and how many the caller has."""
        conditions = [] if (owner := self.caller.only_own) is None else [Study.owner == owner]
        query = select(Study).where(*conditions).order_by(Study.id.desc()).limit(limit).offset(offset)
        with self._reading() as session:
            studies = [self._record(session, study) for study in session.scalars(query).all()]
            return studies, session.scalar(select(func.count()).select_from(Study).where(*conditions)) or 0

    def cancel(self, study_id: int, now: datetime) -> StudyRecord | None:
        """Mark the study cancelled and cancel each of its unfinished designs (running ones at their next step);
        the study as it then is, or None when there is no such study (of the caller's).

        Each design is cancelled in a transaction of its own, as ``POST /designs/{id}/cancel`` would: a design
        that ends locks its study's row after its own, so one transaction locking the study first and then its
        designs could deadlock with a worker finishing one of them.
        """
        with self._writing() as session:
            study = self._row(session, Study, study_id)
            if study is None:
                return None
            session.execute(update(Study).where(Study.id == study.id).values(cancel_requested=True))
            designs = DesignStore._of_study(session, study.id)
            unfinished = [design.id for design in designs if not design.status.is_final()]
        for design_id in unfinished:
            self._designs.request_cancel(design_id, now)
        return self.get(study_id)
