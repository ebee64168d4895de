"""/studies: which edge or sensor to add, and which may go — one queued design per candidate change."""

from __future__ import annotations

from functools import partial
from typing import Annotated

from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session

from dse_engine import FieldError, ProblemError
from dse_engine.io import plots
from service.api import events
from service.api.deps import OWNER, CallerDep, DatabaseDep, ReadSession, RepositoryDep, SettingsDep
from service.api.files import IMAGE_MEDIA_TYPES, IMAGE_RESPONSE, Format, Height, Width
from service.api.lookups import refusal
from service.api.polling import LINK_HEADER, RETRY_AFTER_HEADER, page_links, retry_after
from service.db.models import Study
from service.db.types import utc_now
from service.errors import ApiError, problem_responses, summary
from service.schemas.studies import StudyDetail, StudyLinks, StudyPage, StudyRequest, StudySummary
from service.status import Status
from service.store import studies
from service.store.repository import MAX_DESIGN_ID, DesignRepository, IdempotencyConflict, QueueFull

router = APIRouter(prefix="/studies", tags=["studies"], responses=problem_responses(422))


def _of_the_request(field: str) -> bool:
    """Whether an error's field is the study's own (``changes[2].source``, ``objective``), not its problem's."""
    return field.split("[", 1)[0].split(".", 1)[0] in ("changes", "objective")


def _detail(session: Session, study: Study) -> StudyDetail:
    document, _, failed = studies.answer(session, study)
    return StudyDetail(
        **dict(document), id=study.id, created_at=study.created_at, failed_designs=failed, links=StudyLinks.of(study.id)
    )


def _find(session: Session, study_id: int) -> Study:
    study = studies.get(session, study_id, session.info.get(OWNER))
    if study is None:
        raise ApiError(404, f"Study {study_id} does not exist; GET /studies lists the studies.")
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
    repository: RepositoryDep,
    settings: SettingsDep,
    caller: CallerDep,
    idempotency_key: Annotated[
        str | None,
        Header(min_length=1, max_length=255, description="The same key with the same body returns the same study."),
    ] = None,
) -> StudyDetail:
    problem = request.problem.to_problem(settings.problem_limits)
    try:
        submission = studies.submit_study(
            repository,
            request.problem,
            problem,
            request.changes,
            request.objective,
            idempotency_key,
            utc_now(),
            owner=caller.owner,
            max_unfinished=settings.max_queued_per_client,
            max_candidates=settings.max_study_candidates,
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
        if not any(_of_the_request(e.field) for e in error.errors):
            raise  # options a design refuses: the problem document's fault, titled as for POST /designs
        raise ApiError(
            422,
            f"The study request is invalid: {summary(error.errors)}.",
            title="Invalid study request",
            errors=error.errors,
        ) from None
    study = submission.study
    response.headers["Location"] = f"/studies/{study.id}"
    if not submission.created:
        response.headers["Idempotent-Replayed"] = "true"
    with repository.database.reading() as session:
        detail = _detail(session, session.get(Study, study.id))
    response.headers.update(retry_after(Status(detail.status).is_final(), settings.retry_after_seconds))
    return detail


@router.get("", summary="List studies, newest first", responses={200: {"headers": LINK_HEADER}})
def list_studies(
    request: Request,
    response: Response,
    session: ReadSession,
    caller: CallerDep,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_DESIGN_ID)] = 0,
) -> StudyPage:
    rows, total = studies.page(session, limit, offset, caller.only_own)
    items = [
        StudySummary(
            id=row.id,
            status=studies.status(row, DesignRepository.of_study(session, row.id)),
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
def get_study(study_id: int, response: Response, session: ReadSession, settings: SettingsDep) -> StudyDetail:
    detail = _detail(session, _find(session, study_id))
    response.headers.update(retry_after(Status(detail.status).is_final(), settings.retry_after_seconds))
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
    database: DatabaseDep,
    caller: CallerDep,
    settings: SettingsDep,
    last_event_id: events.LastEventId = None,
) -> StreamingResponse:
    # Its own short read, not the request's session, which would stay open as long as the stream.
    with database.reading() as session:
        session.info[OWNER] = caller.only_own
        _find(session, study_id)
    snapshot = partial(events.study_snapshot, database, study_id, caller.only_own)
    return events.event_stream(snapshot, last_event_id, settings)


@router.post(
    "/{study_id}/cancel",
    summary="Cancel what has not run; running candidates stop at their next iteration",
    responses=problem_responses(404),
)
def cancel_study(study_id: int, repository: RepositoryDep, session: ReadSession) -> StudyDetail:
    study = _find(session, study_id)
    studies.request_cancel_study(repository, study, utc_now())
    with repository.database.reading() as fresh:
        return _detail(fresh, fresh.get(Study, study.id))


@router.get(
    "/{study_id}/plots/ranking.{format}",
    summary="A bar per candidate: ρ(S) (or the total MSE for min_variance), the base problem as a line",
    response_class=Response,
    responses={**IMAGE_RESPONSE, **problem_responses(404)},
)
def ranking_plot(
    study_id: int,
    format: Format,
    session: ReadSession,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    document, _, _ = studies.answer(session, _find(session, study_id))
    image = plots.ranking_plot(document, format=format.value, width=width, height=height)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])
