"""/designs: submit, list, read, cancel; the gains, history and simulations of a design."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query, Response

from dse_engine import (
    Outcome,
    ProblemDocument,
    ProblemError,
    StochasticOptions,
    Verification,
    simulate,
    simulate_stochastic,
)
from dse_engine.simulation.noisy_trajectories import stochastic_trajectories
from service.api import views
from service.api.deps import CallerDep, DatabaseDep, ReadSession, SettingsDep
from service.api.routes import exports
from service.db.models import FINISHED, DesignStatus
from service.db.types import utc_now
from service.errors import ApiError, problem_responses
from service.schemas import (
    DesignDetail,
    DesignGains,
    DesignPage,
    DesignResultDocument,
    History,
    Iteration,
    Simulation,
    SimulationRequest,
    StochasticSimulation,
)
from service.store import designs

router = APIRouter(prefix="/designs", tags=["designs"], responses=problem_responses(422))


@router.post(
    "",
    status_code=202,
    summary="Queue a design",
    response_description="Accepted; `Location` names the design to poll.",
    responses=problem_responses(429),
)
def submit_design(
    document: ProblemDocument,
    response: Response,
    database: DatabaseDep,
    settings: SettingsDep,
    caller: CallerDep,
    idempotency_key: Annotated[
        str | None,
        Header(
            min_length=1,
            max_length=255,
            description="Makes retries safe: the same key with the same body returns the same"
            " design; with another body the request is refused with 422.",
        ),
    ] = None,
) -> DesignDetail:
    problem = document.to_problem(settings.limits)  # shapes, graph and limits: 422 now, not a failed job later
    if errors := problem.design_errors(settings.limits):
        raise ProblemError(errors)
    try:
        submission = designs.submit(
            database,
            document,
            idempotency_key,
            utc_now(),
            owner=caller.owner,
            max_unfinished=settings.max_queued_per_client,
        )
    except (designs.IdempotencyConflict, designs.QueueFull) as refused:
        raise views.refusal(refused, settings.heartbeat_seconds, "design") from None
    design = submission.design
    response.headers["Location"] = f"/designs/{design.id}"
    if not submission.created:
        response.headers["Idempotent-Replayed"] = "true"
    with database.reading() as session:
        return views.detail(session, design, settings.max_attempts)


@router.get("", summary="List designs, newest first")
def list_designs(
    session: ReadSession,
    caller: CallerDep,
    status: DesignStatus | None = None,
    outcome: Annotated[Outcome | None, Query(description="Only designs that succeeded with this outcome.")] = None,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=designs.MAX_DESIGN_ID)] = 0,
) -> DesignPage:
    outcome_value = outcome.value if outcome is not None else None
    rows, total = designs.page(session, status, limit, offset, caller.only_own, outcome_value)
    return DesignPage(items=[views.summary(row) for row in rows], total=total, limit=limit, offset=offset)


@router.get("/{design_id}", summary="Status, outcome and live progress", responses=problem_responses(404))
def get_design(design_id: int, session: ReadSession, settings: SettingsDep) -> DesignDetail:
    return views.detail(session, views.find(session, design_id), settings.max_attempts)


@router.get(
    "/{design_id}/problem",
    summary="The problem document the design was submitted with, options included",
    responses=problem_responses(404),
)
def get_problem(design_id: int, session: ReadSession) -> ProblemDocument:
    return ProblemDocument.model_validate(views.find(session, design_id).problem)


@router.get(
    "/{design_id}/result",
    summary="RESULT.json: outcome, history, verification, certificate, performance and gains",
    description="Exactly what `dse design` writes for the same problem. 409 while the design is queued or"
    " running, and when it failed.",
    responses=problem_responses(404, 409),
)
def get_result(design_id: int, session: ReadSession) -> DesignResultDocument:
    stored = views.result(session, views.find(session, design_id))
    return DesignResultDocument.model_validate(stored.model_dump())


@router.get(
    "/{design_id}/gains",
    summary="The verified gains, as JSON or as a NumPy .npz or MATLAB .mat file",
    response_model=DesignGains,
    responses={**problem_responses(404, 409), 200: exports.GAINS_FILE_RESPONSE},
)
def get_gains(
    design_id: int, session: ReadSession, format: exports.GainsFormatQuery = exports.GainsFormat.JSON
) -> DesignGains | Response:
    design = views.find(session, design_id)
    problem, gains = views.stored_gains(session, design)
    if format is not exports.GainsFormat.JSON:
        return exports.gains_file(design, problem, gains, format)
    return DesignGains(
        design_id=design.id,
        **gains.to_document(problem).model_dump(),
        verification=Verification.model_validate(design.verification),
    )


@router.get(
    "/{design_id}/history",
    summary="Convergence history of the current attempt, one row per iteration",
    responses=problem_responses(404),
)
def get_history(design_id: int, session: ReadSession) -> History:
    design = views.find(session, design_id)
    rows = designs.history(session, design)
    return History(
        design_id=design.id,
        status=DesignStatus(design.status),
        attempt=design.attempt,
        iterations=[Iteration.model_validate(row) for row in rows],
    )


@router.post(
    "/{design_id}/cancel",
    summary="Cancel a design",
    response_description="200 once cancelled (a queued design is, at once); 202 while a running"
    " one is stopping at its next iteration.",
    status_code=200,
    responses={**problem_responses(404, 409), 202: {"model": DesignDetail}},
)
def cancel_design(
    design_id: int, response: Response, database: DatabaseDep, settings: SettingsDep, caller: CallerDep
) -> DesignDetail:
    design = designs.request_cancel(database, design_id, utc_now(), caller.only_own)
    if design is None:
        raise ApiError(404, f"Design {design_id} does not exist; GET /designs lists the designs.")
    status = DesignStatus(design.status)
    if status in FINISHED and status is not DesignStatus.CANCELLED:
        raise ApiError(409, f"Design {design.id} has already {status}; there is nothing to cancel.")
    if status is DesignStatus.RUNNING:
        response.status_code = 202
    with database.reading() as session:
        return views.detail(session, design, settings.max_attempts)


@router.post(
    "/{design_id}/simulations",
    summary="Simulate the observers with the design's gains, noise-free or as Monte Carlo runs",
    description="Without `noise` (here or in the design's `options.noise`), `link_loss` and with one run, the"
    " exact noise-free error norms. Otherwise `runs` Monte Carlo runs with process and measurement noise and"
    " messages lost with probability `link_loss`: a lost message makes the receiver use its own estimate in place"
    " of the neighbour's in every term of eq. (observer) for that step. The answer then adds, per node, the RMSE"
    " over runs and its 5th/95th percentiles for t = 0..T, the empirical steady-state MSE (mean over the last half"
    " of the horizon), the exact steady-state MSE without loss and the realised loss rate.",
    response_model=Simulation | StochasticSimulation,
    responses=problem_responses(404, 409),
)
def simulate_design(
    design_id: int, request: SimulationRequest, session: ReadSession, settings: SettingsDep
) -> Simulation | StochasticSimulation:
    design = views.find(session, design_id)
    problem, gains = views.stored_gains(session, design)
    given = {"x0": request.x0, "xhat0": request.xhat0, "inputs": request.input}
    options = StochasticOptions.model_validate(request.model_dump(include=set(StochasticOptions.model_fields)))
    try:
        if not request.is_stochastic(problem):
            result = simulate(
                problem,
                gains,
                request.steps,
                seed=request.seed,
                trajectories=request.trajectories,
                max_steps=settings.max_simulation_steps,
                **given,
            )
            return Simulation(design_id=design.id, **result.to_document().model_dump())
        limits = settings.stochastic_limits
        statistics = simulate_stochastic(problem, gains, request.steps, options, limits=limits, **given)
        trajectories = None
        if request.trajectories:
            trajectories = stochastic_trajectories(problem, gains, request.steps, options, limits=limits, **given)
    except ProblemError as error:
        raise ApiError(
            422,
            f"The simulation request does not fit design {design.id}: {error}.",
            title="Invalid simulation request",
            errors=error.errors,
        ) from None
    answer = StochasticSimulation(design_id=design.id, **dict(statistics))
    if trajectories is not None:
        note = answer.precision_note or trajectories.precision_note
        answer = answer.model_copy(update={"trajectories": trajectories.to_dict(), "precision_note": note})
    return answer
