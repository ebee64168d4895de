"""Studies as the API answers them: the designs a study request asks for, and its ranked document
from its designs so far. Numerics over records; the tables are :class:`service.store.studies.StudyStore`'s."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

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
from service.status import Status
from service.store.problems import accepted_problem
from service.store.records import DesignRecord, StudyRecord
from service.store.studies import NewStudy


class TooManyCandidates(Exception):
    def __init__(self, count: int, limit: int):
        super().__init__(count, limit)
        self.count = count
        self.limit = limit


def new_study(
    document: ProblemDocument, problem: Problem, changes: list[Any], objective: str, *, max_candidates: int
) -> NewStudy:
    """The study's base design and one design per candidate change, as the store queues them.

    Raises :class:`~dse_engine.ProblemError` for invalid changes or objective, and :class:`TooManyCandidates`.
    """
    base = prepare(problem, objective)  # type: ignore[arg-type]
    candidates = candidate_changes(base, changes)
    if len(candidates) > max_candidates:
        raise TooManyCandidates(len(candidates), max_candidates)
    return NewStudy(
        problem=document.model_dump(mode="json"),
        changes=changes,
        objective=objective,
        base=problem_to_document(base),
        candidates=tuple(
            (problem_to_document(apply_change(base, change)), change.model_dump(mode="json")) for change in candidates
        ),
    )


def _figures_document(design: DesignRecord) -> dict[str, Any]:
    """What the ranking needs of a finished design: its outcome, message and figures (no gains)."""
    return {
        "outcome": design.outcome or Outcome.CANCELLED.value,
        "message": design.message or design.error or "",
        "verification": design.verification,
        "performance": design.performance,
    }


MAX_CACHED_FLOORS = 4096  # candidates' floors kept between reads; each is a few numbers per node
_floors_cache: OrderedDict[tuple[str, str], Floors] = OrderedDict()
_floors_lock = threading.Lock()


def _cached_floors(study: StudyRecord, change: Change | None, problem: Callable[[], Problem]) -> Floors:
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


def answer(study: StudyRecord) -> tuple[StudyDocument, list[int]]:
    """The study document from its designs so far, and the ids of candidates that failed.

    The floors are computed here from the study's problem and each change, as a local study
    computes them: a candidate the analysis refuses, or whose design finds no gains, still has them.
    """
    base_design, candidates = study.designs[0], study.designs[1:]
    problem = accepted_problem(study.problem)
    base = None
    if base_design.status.is_final() and base_design.status is not Status.FAILED:
        base_floors = _cached_floors(study, None, lambda: problem)
        base = Figures.read(_figures_document(base_design), base_floors)
    results, failed = [], []
    for design in candidates:
        if not design.status.is_final():
            continue
        if design.status is Status.FAILED:
            failed.append(design.id)
            continue
        change = CHANGE.validate_python(design.study_change)
        candidate_floors = _cached_floors(study, change, lambda change=change: apply_change(problem, change))
        results.append(
            CandidateResult.from_document(change, _figures_document(design), candidate_floors, design_id=design.id)
        )
    ranked = study_document(
        study.objective,  # type: ignore[arg-type]
        base,
        results,
        total=study.total,
        status=study.status.value,  # type: ignore[arg-type]
        lossy=has_link_loss(problem),
    )
    return ranked, failed
