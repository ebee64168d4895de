"""/designs: submit, list, read, cancel; a design's problem, result, gains (JSON, .npz, .mat), history,
simulations and pictures (convergence, errors). Its comparisons are a resource of their own."""

from __future__ import annotations

from datetime import UTC, datetime
from functools import partial
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from pydantic import BeforeValidator

from dse_engine import (
    FieldError,
    Outcome,
    ProblemDocument,
    ProblemError,
    StochasticOptions,
    Verification,
    refusals,
    simulate,
    simulate_stochastic,
)
from dse_engine.io import plots
from dse_engine.simulation.noisy_trajectories import stochastic_trajectories
from service import links
from service.api import events, files
from service.api.deps import DesignsDep, SettingsDep
from service.api.files import IMAGE_MEDIA_TYPES, IMAGE_RESPONSE, Format, Height, Width
from service.api.lookups import find_design, refusal, stored_gains, stored_result, unknown_design
from service.api.polling import (
    ETAG_HEADER,
    LINK_HEADER,
    NOT_MODIFIED,
    RETRY_AFTER_HEADER,
    IfNoneMatch,
    conditional,
    page_links,
    retry_after,
)
from service.db.types import utc_now
from service.errors import ApiError, problem_responses
from service.schemas.designs import (
    DesignDetail,
    DesignGains,
    DesignPage,
    DesignResultDocument,
    DesignSummary,
    History,
    Iteration,
    Simulation,
    SimulationRequest,
    StochasticSimulation,
)
from service.status import Status
from service.store.base import MAX_ID
from service.store.problems import stored_problem
from service.store.records import DesignRecord
from service.store.repository import DesignStore, IdempotencyConflict, QueueFull

router = APIRouter(prefix="/designs", tags=["designs"], responses=problem_responses(422))
# The pictures of a design, listed under a tag of their own in the API docs.
plots_router = APIRouter(prefix="/designs", tags=["plots"], responses=problem_responses(404, 409, 422))


def _detail(designs: DesignStore, design: DesignRecord, max_attempts: int) -> DesignDetail:
    return DesignDetail.of(design, designs.latest(design), max_attempts)


@router.post(
    "",
    status_code=202,
    summary="Queue a design",
    response_description="Accepted; `Location` names the design to poll, `Retry-After` when to.",
    responses={**problem_responses(429), 202: {"headers": RETRY_AFTER_HEADER}},
)
def submit_design(
    document: ProblemDocument,
    response: Response,
    designs: DesignsDep,
    settings: SettingsDep,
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
    problem = document.to_problem(settings.problem_limits)  # shapes, graph and limits: 422 now, not a failed job later
    if errors := refusals(problem, settings.design_limits):
        raise ProblemError(errors)
    try:
        submission = designs.submit(
            document,
            idempotency_key,
            utc_now(),
            limits=settings.design_limits,
            max_unfinished=settings.max_queued_per_client,
        )
    except (IdempotencyConflict, QueueFull) as refused:
        raise refusal(refused, settings.heartbeat_seconds, "design") from None
    design = submission.design
    response.headers["Location"] = links.design_path(design.id)
    if not submission.created:
        response.headers["Idempotent-Replayed"] = "true"
    response.headers.update(retry_after(design.status.is_final(), settings.retry_after_seconds))
    return _detail(designs, design, settings.max_attempts)


def _utc(moment: datetime | None) -> datetime | None:
    """A query's time; one without an offset is UTC."""
    if moment is None or moment.tzinfo is not None:
        return moment
    return moment.replace(tzinfo=UTC)


def _iso_8601(value: object) -> object:
    """pydantic takes a number as a Unix time; a query's time is ISO-8601 text only, as its schema says."""
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return value
        raise ValueError(f"expected an ISO-8601 date and time such as 2026-12-16T20:00:00Z, got the number {value}")
    return value


CreatedQuery = Annotated[
    datetime | None,
    BeforeValidator(_iso_8601),
    Query(description="ISO-8601 (UTC when it has no offset); the bound itself is excluded."),
]


@router.get("", summary="List designs, newest first", responses={200: {"headers": LINK_HEADER}})
def list_designs(
    request: Request,
    response: Response,
    designs: DesignsDep,
    status: Status | None = None,
    outcome: Annotated[Outcome | None, Query(description="Only designs that succeeded with this outcome.")] = None,
    idempotency_key: Annotated[
        str | None, Query(min_length=1, max_length=255, description="Only the design submitted with this key.")
    ] = None,
    study_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="Only the designs of this study.")] = None,
    created_after: CreatedQuery = None,
    created_before: CreatedQuery = None,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> DesignPage:
    rows, total = designs.page(
        status,
        limit,
        offset,
        outcome.value if outcome is not None else None,
        idempotency_key=idempotency_key,
        study_id=study_id,
        created_after=_utc(created_after),
        created_before=_utc(created_before),
    )
    response.headers.update(page_links(request, limit, offset, total))
    return DesignPage(items=[DesignSummary.of(row) for row in rows], total=total, limit=limit, offset=offset)


@router.get(
    "/{design_id}",
    summary="Status, outcome and live progress",
    response_model=DesignDetail,
    responses={
        **problem_responses(404),
        **NOT_MODIFIED,
        200: {"headers": {**ETAG_HEADER, **RETRY_AFTER_HEADER}},
    },
)
def get_design(
    design_id: int, designs: DesignsDep, settings: SettingsDep, if_none_match: IfNoneMatch = None
) -> Response:
    polled = designs.polled(design_id)
    if polled is None:
        raise unknown_design(design_id)
    design, latest = polled
    detail = DesignDetail.of(design, latest, settings.max_attempts)
    waiting = retry_after(design.status.is_final(), settings.retry_after_seconds)
    return conditional(detail, if_none_match, waiting)


@router.get(
    "/{design_id}/events",
    summary="Progress as server-sent events: each history row and each status change, until the design ends",
    description=events.EVENTS_DESCRIPTION,
    response_class=StreamingResponse,
    responses={**events.EVENTS_RESPONSE, **problem_responses(404)},
)
def design_events(
    design_id: int,
    designs: DesignsDep,
    settings: SettingsDep,
    last_event_id: events.LastEventId = None,
) -> StreamingResponse:
    find_design(designs, design_id)
    snapshot = partial(events.design_snapshot, designs, design_id)
    return events.event_stream(snapshot, last_event_id, settings)


@router.get(
    "/{design_id}/problem",
    summary="The problem document as validated and stored: defaults filled in, numbers as floats",
    description="Not the bytes sent: every option with its value, unused keys as null (`graph` when `edges` were"
    " given), numbers as floats and node ids as strings. It is a valid problem document: POST it to design the"
    " same problem again.",
    responses=problem_responses(404),
)
def get_problem(design_id: int, designs: DesignsDep) -> ProblemDocument:
    return ProblemDocument.model_validate(find_design(designs, design_id).problem)


@router.get(
    "/{design_id}/result",
    summary="RESULT.json: outcome, history, verification, certificate, performance and gains",
    description="Exactly what `dse design` writes for the same problem. 409 while the design is queued or"
    " running, and when it failed.",
    response_model=DesignResultDocument,
    responses={**problem_responses(404, 409), **NOT_MODIFIED, 200: {"headers": ETAG_HEADER}},
)
def get_result(design_id: int, designs: DesignsDep, if_none_match: IfNoneMatch = None) -> Response:
    stored = stored_result(designs, find_design(designs, design_id))
    return conditional(DesignResultDocument.model_validate(stored.model_dump()), if_none_match)


@router.get(
    "/{design_id}/gains",
    summary="The verified gains, as JSON or as a NumPy .npz or MATLAB .mat file",
    response_model=DesignGains,
    responses={**problem_responses(404, 409), 200: files.GAINS_FILE_RESPONSE},
)
def get_gains(
    design_id: int, designs: DesignsDep, format: files.GainsFormatQuery = files.GainsFormat.JSON
) -> DesignGains | Response:
    design = find_design(designs, design_id)
    problem, gains = stored_gains(designs, design)
    if format is not files.GainsFormat.JSON:
        return files.gains_file(design, problem, gains, format)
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
def get_history(design_id: int, designs: DesignsDep) -> History:
    found = designs.history(design_id)
    if found is None:
        raise unknown_design(design_id)
    design, rows = found
    return History(
        design_id=design.id,
        status=design.status,
        attempt=design.attempt,
        iterations=[Iteration.of(row) for row in rows],
    )


@router.post(
    "/{design_id}/cancel",
    summary="Cancel a design",
    response_description="200 once cancelled (a queued design is, at once); 202 while a running"
    " one is stopping at its next iteration.",
    status_code=200,
    responses={**problem_responses(404, 409), 202: {"model": DesignDetail}},
)
def cancel_design(design_id: int, response: Response, designs: DesignsDep, settings: SettingsDep) -> DesignDetail:
    design = designs.request_cancel(design_id, utc_now())
    if design is None:
        raise unknown_design(design_id)
    status = design.status
    if status.is_final() and status is not Status.CANCELLED:
        raise ApiError(409, f"Design {design.id} has already {status}; there is nothing to cancel.")
    if status is Status.RUNNING:
        response.status_code = 202
    return _detail(designs, design, settings.max_attempts)


@router.post(
    "/{design_id}/simulations",
    summary="Simulate the observers with the design's gains, noise-free or as Monte Carlo runs",
    description="Without `noise` (here or in the design's `options.noise`), `link_loss` and with one run, the"
    " exact noise-free error norms. Otherwise `runs` Monte Carlo runs with process and measurement noise and"
    " messages lost with probability `link_loss`: a lost message makes the receiver use its own estimate in place"
    " of the neighbour's in every term of eq. (observer) for that step. The answer then adds, per node, the RMSE"
    " over runs and its 5th/95th percentiles for t = 0..T, the empirical steady-state MSE (mean over the last half"
    " of the horizon) and its standard error, the exact steady-state MSE without and with the loss, the realised"
    " loss rate, and a trust_note when the Monte Carlo mean cannot be trusted.",
    response_model=Simulation | StochasticSimulation,
    responses=problem_responses(404, 409),
)
def simulate_design(
    design_id: int, request: SimulationRequest, designs: DesignsDep, settings: SettingsDep
) -> Simulation | StochasticSimulation:
    design = find_design(designs, design_id)
    problem, gains = stored_gains(designs, design)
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


@plots_router.get(
    "/{design_id}/plots/convergence.{format}",
    summary="The design's history, program by program: ρ(S), each row's objective, ‖Q_kP_k − I‖ of CCL steps",
    description="From the recorded history of the current attempt, so also while the design runs and for a"
    " design that ended without gains. 409 while no iteration is recorded.",
    response_class=Response,
    responses=IMAGE_RESPONSE,
)
def convergence_plot(
    design_id: int,
    format: Format,
    designs: DesignsDep,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    found = designs.history(design_id)
    if found is None:
        raise unknown_design(design_id)
    design, rows = found
    history = [row.record for row in rows]
    if not history:
        raise ApiError(
            409,
            f"Design {design.id} is {design.status} and has no recorded iterations to plot"
            + (f": {design.message}" if design.message else "; poll GET /designs/{design.id} until it runs."),
        )
    lower_bound = design.objective_lower_bound
    if lower_bound is None:  # recorded when the run ends; while it runs, Lemma 1's bound 2N·n_x
        problem = stored_problem(design)
        lower_bound = 2.0 * problem.stacked_states
    image = plots.convergence_plot(history, lower_bound, format=format.value, width=width, height=height)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])


@plots_router.get(
    "/{design_id}/plots/errors.{format}",
    summary="Estimation error ‖x(t) − x̂_i(t)‖ of every node over t = 0..steps, log scale (the paper's Fig. 3)",
    description="Simulates the verified gains from x(0) and x̂_i(0) drawn with `seed`, as"
    " `POST /designs/{id}/simulations` with the same `steps` and `seed` does (that route also takes given"
    " initial states and inputs, and returns the numbers). 409 until the design has succeeded as feasible.",
    response_class=Response,
    responses=IMAGE_RESPONSE,
)
def error_plot(
    design_id: int,
    format: Format,
    designs: DesignsDep,
    settings: SettingsDep,
    steps: Annotated[int, Query(ge=0, description="T: the plot covers t = 0..T.")] = 50,
    seed: Annotated[int, Query(ge=0, description="Seed for x(0) and x̂_i(0).")] = 0,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    design = find_design(designs, design_id)
    problem, gains = stored_gains(designs, design)
    try:
        simulation = simulate(problem, gains, steps, seed=seed, max_steps=settings.max_simulation_steps)
    except ProblemError as error:  # the engine's limit on steps, which are a query parameter here
        errors = [FieldError(f"query.{item.field}", item.message) for item in error.errors]
        raise ApiError(422, f"The request is invalid: {error}.", title="Invalid request", errors=errors) from None
    rho = (design.verification or {}).get("spectral_radius")
    title = f"Design {design.id}: estimation error at each node" + (f", ρ(S) = {rho:.4g}" if rho is not None else "")
    image = plots.error_plot(simulation, format=format.value, width=width, height=height, title=title)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])
