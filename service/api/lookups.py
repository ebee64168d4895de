"""The design a request names and what it must have, with the 404, 409 and 429 answers in one place.

The designs and comparisons routes look designs up here; the studies routes share :func:`refusal`.
"""

from __future__ import annotations

from dse_engine import DesignResult, Gains, Problem
from service.errors import ApiError
from service.status import Status
from service.store.problems import stored_problem
from service.store.records import DesignRecord
from service.store.repository import DesignStore, IdempotencyConflict, QueueFull


def unknown_design(design_id: int) -> ApiError:
    return ApiError(404, f"Design {design_id} does not exist; GET /designs lists the designs.")


def find_design(designs: DesignStore, design_id: int) -> DesignRecord:
    """The design, 404 when it does not exist or (with API keys) another key submitted it:
    the store knows whose designs its caller may see."""
    design = designs.get(design_id)
    if design is None:
        raise unknown_design(design_id)
    return design


def stored_result(designs: DesignStore, design: DesignRecord) -> DesignResult:
    """The stored result; 409 while the design is queued or running, or when it failed."""
    result = designs.result(design)
    if result is None:
        failed = design.status is Status.FAILED
        reason = f": {design.error}" if design.error and failed else ""
        raise ApiError(
            409,
            f"Design {design.id} is {design.status} and has no result{reason}"
            + ("" if failed else f"; poll GET /designs/{design.id} until it has ended."),
        )
    return result


def _require_gains(design: DesignRecord) -> None:
    """409 unless the design succeeded with verified gains."""
    if design.status is not Status.SUCCEEDED:
        raise ApiError(
            409,
            f"Design {design.id} is {design.status}; gains exist once it has succeeded with"
            f" outcome feasible. Poll GET /designs/{design.id} until then.",
        )
    if not design.has_gains:
        raise ApiError(
            409,
            f"Design {design.id} succeeded with outcome {design.outcome} and has no gains: {design.message}",
        )


def stored_gains(designs: DesignStore, design: DesignRecord) -> tuple[Problem, Gains]:
    """The problem and the verified gains of a design; 409 when it has none."""
    _require_gains(design)
    problem = stored_problem(design)
    gains = designs.gains(design, problem)
    if gains is None:
        raise ApiError(500, f"Design {design.id} is feasible but its gains are missing from the database.")
    return problem, gains


def refusal(error: IdempotencyConflict | QueueFull, retry_after: float, what: str) -> ApiError:
    """The problem+json answer to a submission (of a ``what``: design or study) that the store refused."""
    if isinstance(error, QueueFull):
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
