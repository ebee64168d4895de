"""Designs rows rendered as response models, and the lookups every design route shares.

Everything a finished design reports comes from :func:`service.store.results.load_result`,
the one mapping of a stored result; these functions only add the queue's own fields.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from dse_engine import DesignResult, Gains, Outcome, Problem
from service.api.deps import OWNER
from service.db.models import Design, DesignStatus
from service.errors import ApiError
from service.schemas import DesignDetail, DesignSummary, Links, Progress
from service.store import designs
from service.store.gains import load_gains
from service.store.results import RESULT_COLUMNS, load_result


def links(design_id: int) -> Links:
    base = f"/designs/{design_id}"
    return Links(
        self=base,
        problem=f"{base}/problem",
        result=f"{base}/result",
        gains=f"{base}/gains",
        history=f"{base}/history",
        cancel=f"{base}/cancel",
        simulations=f"{base}/simulations",
    )


def has_gains(design: Design) -> bool:
    return design.status == DesignStatus.SUCCEEDED and design.outcome == Outcome.FEASIBLE.value


def summary(design: Design) -> DesignSummary:
    return DesignSummary(
        id=design.id,
        status=DesignStatus(design.status),
        outcome=design.outcome,
        has_gains=has_gains(design),
        attempt=design.attempt,
        created_at=design.created_at,
        started_at=design.started_at,
        finished_at=design.finished_at,
        links=links(design.id),
    )


def detail(session: Session, design: Design, max_attempts: int) -> DesignDetail:
    latest = designs.latest_iteration(session, design)
    # The result's own fields, as the worker stored them (partly set while a design runs).
    reported = {name: getattr(design, name) for name in RESULT_COLUMNS}
    return DesignDetail(
        **summary(design).model_dump(),
        **reported,
        progress=Progress.model_validate(latest) if latest is not None else None,
        cancel_requested=design.cancel_requested,
        heartbeat_at=design.heartbeat_at,
        max_attempts=max_attempts,
        error=design.error,
    )


def find(session: Session, design_id: int) -> Design:
    """The design, 404 when it does not exist or (with API keys) another key submitted it:
    the request's session knows whose designs its caller may see."""
    design = designs.get(session, design_id, session.info.get(OWNER))
    if design is None:
        raise ApiError(404, f"Design {design_id} does not exist; GET /designs lists the designs.")
    return design


def result(session: Session, design: Design) -> DesignResult:
    """The stored result; 409 while the design is queued or running, or when it failed."""
    stored = load_result(session, design)
    if stored is None:
        reason = f": {design.error}" if design.error and design.status == DesignStatus.FAILED else ""
        raise ApiError(
            409,
            f"Design {design.id} is {design.status} and has no result{reason}"
            + ("" if design.status == DesignStatus.FAILED else f"; poll GET /designs/{design.id} until it has ended."),
        )
    return stored


def require_gains(design: Design) -> None:
    """409 unless the design succeeded with verified gains."""
    if design.status != DesignStatus.SUCCEEDED:
        raise ApiError(
            409,
            f"Design {design.id} is {design.status}; gains exist once it has succeeded with"
            f" outcome feasible. Poll GET /designs/{design.id} until then.",
        )
    if design.outcome != Outcome.FEASIBLE.value:
        raise ApiError(
            409,
            f"Design {design.id} succeeded with outcome {design.outcome} and has no gains: {design.message}",
        )


def stored_gains(session: Session, design: Design) -> tuple[Problem, Gains]:
    """The problem and the verified gains of a design; 409 when it has none."""
    require_gains(design)
    problem = designs.stored_problem(design)
    gains = load_gains(session, design.id, problem)
    if gains is None:
        raise ApiError(500, f"Design {design.id} is feasible but its gains are missing from the database.")
    return problem, gains


def refusal(error: designs.IdempotencyConflict | designs.QueueFull, retry_after: float, what: str) -> ApiError:
    """The problem+json answer to a submission (of a ``what``: design or study) that the store refused."""
    if isinstance(error, designs.QueueFull):
        return ApiError(
            429,
            f"You have {error.unfinished} designs queued or running; the limit is {error.limit}"
            f" (DSE_MAX_QUEUED_PER_CLIENT, a study's candidates counted); submit more once some have finished.",
            title="Too many unfinished designs",
            headers={"Retry-After": str(max(1, round(retry_after)))},
        )
    if error.design_id is None:
        detail = f"Idempotency-Key '{error.key}' is in use by another client; use a key of your own."
    else:
        detail = (
            f"Idempotency-Key '{error.key}' was used for {what} {error.design_id} with a different body; send that"
            f" body again, or use a new key for a new {what}."
        )
    return ApiError(422, detail, title="Idempotency-Key reused")
