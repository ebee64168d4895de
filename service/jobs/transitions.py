"""Compare-and-set on a design's (status, attempt): the only way its status changes.

Like procrastinate's queries, each transition names the state it expects; when no
row is in that state the transition raises instead of silently doing nothing, so
a late worker can never reopen a finished design or overwrite a newer run. Which
status may follow which is declared once, in :data:`ALLOWED`.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import ColumnElement, select, update
from sqlalchemy.orm import Session

from service.db.models import Design, DesignStatus

Q, R, S, F, C = (
    DesignStatus.QUEUED,
    DesignStatus.RUNNING,
    DesignStatus.SUCCEEDED,
    DesignStatus.FAILED,
    DesignStatus.CANCELLED,
)
# status → the statuses a compare-and-set may move it to (itself: other columns change, the status stays).
ALLOWED: dict[DesignStatus, frozenset[DesignStatus]] = {
    Q: frozenset({R, C}),  # claimed by a worker; cancelled before it started
    R: frozenset({R, S, F, C, Q}),  # progress and lease renewal; an outcome; failure; cancel; requeued
    S: frozenset(),
    F: frozenset(),
    C: frozenset(),
}


class TransitionError(RuntimeError):
    """The design was not in the state a transition expected."""


def fence(
    design_id: int, expected_status: DesignStatus, expected_attempt: int, expected_worker_id: str | None = None
) -> list[ColumnElement[bool]]:
    """The conditions under which a design is still in the expected state (and, with a worker id, run)."""
    conditions = [
        Design.id == design_id,
        Design.status == expected_status.value,
        Design.attempt == expected_attempt,
    ]
    if expected_worker_id is not None:
        conditions.append(Design.worker_id == expected_worker_id)
    return conditions


def compare_and_set(
    session: Session,
    design_id: int,
    *,
    expected_status: DesignStatus,
    expected_attempt: int,
    expected_worker_id: str | None = None,
    to: DesignStatus | None = None,
    **values: Any,
) -> None:
    """UPDATE designs SET ... WHERE id = :id AND status = :expected AND attempt = :expected.

    ``expected_worker_id``, when given, also fences on the run's owner: two executions
    of one attempt (a Dask task rescheduled after its worker died) never both write.
    ``to`` is the new status (``None`` keeps it); ``values`` are further columns,
    ``attempt`` among them when a run is requeued. A change :data:`ALLOWED` does not
    list is a bug in the caller and raises ``ValueError`` before anything is written.
    """
    target = to or expected_status
    if target not in ALLOWED[expected_status]:
        raise ValueError(f"a design that is {expected_status.value} cannot become {target.value}")
    if to is not None:
        values["status"] = to.value
    conditions = fence(design_id, expected_status, expected_attempt, expected_worker_id)
    result = session.execute(
        update(Design).where(*conditions).values(**values).execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:
        raise TransitionError(
            f"design {design_id} is no longer {expected_status.value} in attempt"
            f" {expected_attempt}; the change to {target.value} was not made"
        )


def read_fenced(session: Session, column: Any, design_id: int, **expected: Any) -> Any:
    """``column`` of the design while it is still in the expected state; :class:`TransitionError` otherwise."""
    row = session.execute(select(column).where(*fence(design_id, **expected))).first()
    if row is None:
        raise TransitionError(f"design {design_id} is no longer {expected['expected_status'].value}")
    return row[0]
