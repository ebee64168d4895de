"""The one mapping between the engine's :class:`~dse_engine.DesignResult` and the design rows.

A result is saved once, when its run ends (:func:`result_columns`, and the gains by
:func:`service.store.gains.gain_rows`); its history rows are written as the run goes
(:func:`iteration_row`). :func:`stored_result` reads it back as the same model, so the
routes, the plots, the exports and the CLI see exactly what the worker stored.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import Any

from dse_engine import DesignResult, GainsDocument, IterationRecord, Outcome
from service.db.models import DesignIteration
from service.status import Status
from service.store.records import REPORTED_FIELDS, DesignRecord, RecordedIteration

HAS_RESULT = frozenset({Status.SUCCEEDED, Status.CANCELLED})


def result_columns(result: DesignResult) -> dict[str, Any]:
    """The designs columns of a result, as the finishing transition writes them."""
    columns = result.model_dump(mode="json", include=set(REPORTED_FIELDS))
    return {**columns, "outcome": None if result.outcome is Outcome.CANCELLED else result.outcome.value}


def iteration_row(design_id: int, attempt: int, record: IterationRecord, now: datetime) -> DesignIteration:
    return DesignIteration(design_id=design_id, attempt=attempt, recorded_at=now, **record.model_dump())


def stored_result(
    design: DesignRecord, history: Sequence[RecordedIteration], gains: GainsDocument | None
) -> DesignResult:
    """The result of a finished design from its row, its history and its gains; the engine's defaults
    stand where a column is null (a design cancelled before it ran)."""
    stored = {name: value for name in REPORTED_FIELDS if (value := getattr(design, name)) is not None}
    outcome = design.outcome or Outcome.CANCELLED.value
    rows = [row.record for row in history]
    return DesignResult.model_validate({**stored, "outcome": outcome, "history": rows, "gains": gains})
