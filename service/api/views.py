"""Designs rows rendered as response models, and the lookups every design route shares."""

from __future__ import annotations

from sqlalchemy.orm import Session

from dse_engine import Gains, Problem, ProblemDocument
from service.api.deps import OWNER
from service.db.models import Design, DesignStatus
from service.errors import ApiError
from service.schemas import DesignDetail, DesignSummary, Links, Progress, Verification
from service.store import designs
from service.store.gains import load_gains


def links(design_id: int) -> Links:
    base = f"/designs/{design_id}"
    return Links(
        self=base,
        gains=f"{base}/gains",
        history=f"{base}/history",
        cancel=f"{base}/cancel",
        simulations=f"{base}/simulations",
    )


def summary(design: Design) -> DesignSummary:
    return DesignSummary(
        id=design.id,
        status=DesignStatus(design.status),
        outcome=design.outcome,
        attempt=design.attempt,
        created_at=design.created_at,
        started_at=design.started_at,
        finished_at=design.finished_at,
        links=links(design.id),
    )


def detail(session: Session, design: Design, max_attempts: int) -> DesignDetail:
    latest = designs.latest_iteration(session, design)
    progress = None
    if latest is not None:
        progress = Progress(
            iteration=latest.index,
            objective=latest.objective,
            complementarity_gap=latest.complementarity_gap,
            spectral_radius=latest.spectral_radius,
            nmi_max_eigenvalue=latest.nmi_max_eigenvalue,
            recorded_at=latest.recorded_at,
        )
    return DesignDetail(
        **summary(design).model_dump(),
        problem=ProblemDocument.model_validate({**design.problem, "options": design.options}),
        message=design.message,
        stop_reason=design.stop_reason,
        iterations=design.iterations,
        seconds=design.seconds,
        objective_lower_bound=design.objective_lower_bound,
        verification=Verification.model_validate(design.verification) if design.verification else None,
        progress=progress,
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


def require_gains(design: Design) -> None:
    """409 unless the design succeeded with verified gains."""
    if design.status != DesignStatus.SUCCEEDED:
        raise ApiError(
            409,
            f"Design {design.id} is {design.status}; gains exist once it has succeeded with"
            f" outcome feasible. Poll GET /designs/{design.id} until then.",
        )
    if design.outcome != "feasible":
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
