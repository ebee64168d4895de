"""/studies: which edge or sensor to add, and which may go — one queued design per candidate change."""

from __future__ import annotations

from functools import partial
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import StreamingResponse

from dse_engine import FieldError, ProblemError
from dse_engine.io import plots
from service import links, studies
from service.api import events
from service.api.deps import SettingsDep, StudiesDep
from service.api.files import IMAGE_MEDIA_TYPES, IMAGE_RESPONSE, Format, Height, Width
from service.api.lookups import refusal
from service.api.polling import LINK_HEADER, RETRY_AFTER_HEADER, page_links, retry_after
from service.db.types import utc_now
from service.errors import ApiError, problem_responses, summary
from service.schemas.studies import StudyDetail, StudyLinks, StudyPage, StudyRequest, StudySummary
from service.store.base import MAX_ID
from service.store.records import StudyRecord
from service.store.repository import IdempotencyConflict, QueueFull
from service.store.studies import StudyStore

router = APIRouter(prefix="/studies", tags=["studies"], responses=problem_responses(422))


def _of_the_request(field: str) -> bool:
    """Whether an error's field is the study's own (``changes[2].source``, ``objective``), not its problem's."""
    return field.split("[", 1)[0].split(".", 1)[0] in ("changes", "objective")


def _in_the_request(error: ProblemError) -> list[FieldError]:
    """The errors with each field a path into the study request, as a type error's is: the problem's under
    ``problem`` (``problem.system.A``), the study's own as they are."""
    return [
        e if _of_the_request(e.field) else FieldError(f"problem.{e.field}" if e.field else "problem", e.message)
        for e in error.errors
    ]


def _detail(study: StudyRecord) -> StudyDetail:
    document, failed = studies.answer(study)
    return StudyDetail(
        **dict(document), id=study.id, created_at=study.created_at, failed_designs=failed, links=StudyLinks.of(study.id)
    )


def _unknown(study_id: int) -> ApiError:
    return ApiError(404, f"Study {study_id} does not exist; GET /studies lists the studies.")


def _find(store: StudyStore, study_id: int) -> StudyRecord:
    study = store.get(study_id)
    if study is None:
        raise _unknown(study_id)
    return study


@router.post(
    "",
    status_code=202,
    summary="Queue a study: one design of the problem and one per candidate change",
    response_description="Accepted; `Location` names the study to poll, `Retry-After` when to.",
    responses={**problem_responses(429), 202: {"headers": RETRY_AFTER_HEADER}},
)
def submit_study(
    request: StudyRequest,
    response: Response,
    store: StudiesDep,
    settings: SettingsDep,
    idempotency_key: Annotated[
        str | None,
        Header(min_length=1, max_length=255, description="The same key with the same body returns the same study."),
    ] = None,
) -> StudyDetail:
    try:
        problem = request.problem.to_problem(settings.problem_limits)
    except ProblemError as error:
        raise ProblemError(_in_the_request(error)) from None
    try:
        study = studies.new_study(
            request.problem,
            problem,
            request.changes,
            request.objective,
            max_candidates=settings.max_study_candidates,
        )
        submission = store.submit(
            study,
            idempotency_key,
            utc_now(),
            limits=settings.design_limits,
            max_unfinished=settings.max_queued_per_client,
        )
    except studies.TooManyCandidates as many:
        raise ApiError(
            422,
            f"The changes name {many.count} candidates; a study takes at most {many.limit}"
            " (DSE_MAX_STUDY_CANDIDATES): list explicit changes instead of a whole kind.",
            title="Too many candidates",
            errors=[FieldError("changes", f"changes name {many.count} candidates, more than {many.limit}")],
        ) from None
    except (IdempotencyConflict, QueueFull) as refused:
        raise refusal(refused, settings.heartbeat_seconds, "study") from None
    except ProblemError as error:
        errors = _in_the_request(error)
        if not any(_of_the_request(e.field) for e in error.errors):
            raise ProblemError(errors) from None  # options a design refuses: titled as for POST /designs
        raise ApiError(
            422, f"The study request is invalid: {summary(errors)}.", title="Invalid study request", errors=errors
        ) from None
    response.headers["Location"] = links.study_path(submission.study.id)
    if not submission.created:
        response.headers["Idempotent-Replayed"] = "true"
    detail = _detail(submission.study)
    response.headers.update(retry_after(submission.study.status.is_final(), settings.retry_after_seconds))
    return detail


@router.get("", summary="List studies, newest first", responses={200: {"headers": LINK_HEADER}})
def list_studies(
    request: Request,
    response: Response,
    store: StudiesDep,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> StudyPage:
    rows, total = store.page(limit, offset)
    items = [
        StudySummary(
            id=row.id,
            status=row.status,
            objective=row.objective,
            total=row.total,
            created_at=row.created_at,
            links=StudyLinks.of(row.id),
        )
        for row in rows
    ]
    response.headers.update(page_links(request, limit, offset, total))
    return StudyPage(items=items, total=total, limit=limit, offset=offset)


@router.get(
    "/{study_id}",
    summary="Status, progress and the ranked results so far",
    responses={**problem_responses(404), 200: {"headers": RETRY_AFTER_HEADER}},
)
def get_study(study_id: int, response: Response, store: StudiesDep, settings: SettingsDep) -> StudyDetail:
    study = _find(store, study_id)
    detail = _detail(study)
    response.headers.update(retry_after(study.status.is_final(), settings.retry_after_seconds))
    return detail


@router.get(
    "/{study_id}/events",
    summary="Progress as server-sent events: each design of the study that ends and each status change",
    description=events.EVENTS_DESCRIPTION,
    response_class=StreamingResponse,
    responses={**events.EVENTS_RESPONSE, **problem_responses(404)},
)
def study_events(
    study_id: int,
    store: StudiesDep,
    settings: SettingsDep,
    last_event_id: events.LastEventId = None,
) -> StreamingResponse:
    _find(store, study_id)
    snapshot = partial(events.study_snapshot, store, study_id)
    return events.event_stream(snapshot, last_event_id, settings)


@router.post(
    "/{study_id}/cancel",
    summary="Cancel what has not run; running candidates stop at their next iteration",
    responses=problem_responses(404),
)
def cancel_study(study_id: int, store: StudiesDep) -> StudyDetail:
    study = store.cancel(study_id, utc_now())
    if study is None:
        raise _unknown(study_id)
    return _detail(study)


@router.get(
    "/{study_id}/plots/ranking.{format}",
    summary="A bar per candidate: ρ(S) (or the total MSE for min_variance), the base problem as a line",
    description="`height` is the least height: with many candidates the picture grows, up to the largest size"
    " allowed, so that every candidate's label is 8 points tall; the base problem's line is named above the bars.",
    response_class=Response,
    responses={**IMAGE_RESPONSE, **problem_responses(404)},
)
def ranking_plot(
    study_id: int,
    format: Format,
    store: StudiesDep,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    document, _ = studies.answer(_find(store, study_id))
    image = plots.ranking_plot(document, format=format.value, width=width, height=height)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])
