"""The one mapping between a :class:`dse_engine.DesignResult` and the database.

A result is saved once, when its run ends (:func:`result_columns` and
:func:`gain_rows` inside the finishing transition); its history rows are written
as the run goes (:func:`iteration_row`). :func:`load_result` reads all of it back
as the same model, so the routes, the plots, the exports and the CLI see exactly
what the worker stored.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy.orm import Session

from dse_engine import DesignResult, IterationRecord, Outcome
from service.db.models import Design, DesignIteration, DesignStatus
from service.store import designs
from service.store.gains import load_gains

# The columns of ``designs`` that hold a result, beside outcome (kept apart: a cancelled design has none).
RESULT_COLUMNS = (
    "message",
    "stop_reason",
    "start",
    "iterations",
    "seconds",
    "objective_lower_bound",
    "verification",
    "certificate",
    "performance",
)
HAS_RESULT = (DesignStatus.SUCCEEDED.value, DesignStatus.CANCELLED.value)


def result_columns(result: DesignResult) -> dict[str, Any]:
    """The values of the result's columns, as the finishing transition writes them."""
    data = result.model_dump(mode="json", include=set(RESULT_COLUMNS))
    cancelled = result.outcome is Outcome.CANCELLED
    return {**data, "outcome": None if cancelled else result.outcome.value}


def iteration_row(design_id: int, attempt: int, record: IterationRecord, now: datetime) -> DesignIteration:
    return DesignIteration(design_id=design_id, attempt=attempt, recorded_at=now, **record.model_dump())


def history(session: Session, design: Design) -> list[IterationRecord]:
    """The history of the design's current attempt as the engine's records."""
    names = IterationRecord.model_fields
    return [
        IterationRecord.model_validate({name: getattr(row, name) for name in names})
        for row in designs.history(session, design)
    ]


def load_result(session: Session, design: Design) -> DesignResult | None:
    """The stored result of a design that has one (succeeded or cancelled); None otherwise."""
    if design.status not in HAS_RESULT:
        return None
    result = DesignResult.model_validate(
        {
            **{name: getattr(design, name) for name in RESULT_COLUMNS},
            "outcome": design.outcome or Outcome.CANCELLED.value,
            "message": design.message or "",
            "iterations": design.iterations or 0,
            "seconds": design.seconds or 0.0,
            "history": history(session, design),
        }
    )
    if design.outcome == Outcome.FEASIBLE.value:
        problem = designs.stored_problem(design)
        gains = load_gains(session, design.id, problem)
        if gains is None:
            raise RuntimeError(f"design {design.id} is feasible but its gains are missing from the database")
        result = result.model_copy(update={"gains": gains.to_document(problem)})
    return result
