"""Compare-and-set on a design's (status, attempt): the only way its status changes.

Like procrastinate's queries, each transition names the state it expects; when no
row is in that state the transition raises instead of silently doing nothing, so
a late worker can never reopen a finished design or overwrite a newer run.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import update
from sqlalchemy.orm import Session

from service.db.models import Design, DesignStatus


class TransitionError(RuntimeError):
    """The design was not in the state a transition expected."""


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
    ``attempt`` among them when a run is requeued.
    """
    if to is not None:
        values["status"] = to.value
    conditions = [
        Design.id == design_id,
        Design.status == expected_status.value,
        Design.attempt == expected_attempt,
    ]
    if expected_worker_id is not None:
        conditions.append(Design.worker_id == expected_worker_id)
    result = session.execute(
        update(Design).where(*conditions).values(**values).execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:
        raise TransitionError(
            f"design {design_id} is no longer {expected_status.value} in attempt"
            f" {expected_attempt}; the change to {(to or expected_status).value} was not made"
        )
