"""/webhooks: register an endpoint for design and study events, list, read and delete it, and see its deliveries."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from sqlalchemy.orm import Session

from dse_engine import FieldError
from service.api.deps import OWNER, CallerDep, DatabaseDep, ReadSession, SettingsDep
from service.db.models import WebhookEndpoint
from service.db.types import utc_now
from service.errors import ApiError, problem_responses
from service.schemas.webhooks import Delivery, DeliveryPage, WebhookCreated, WebhookList, WebhookRequest, WebhookSummary
from service.store import webhooks as store
from service.webhooks.addresses import AddressPolicy, Refused

router = APIRouter(prefix="/webhooks", tags=["webhooks"], responses=problem_responses(422))


def _find(session: Session, endpoint_id: int) -> WebhookEndpoint:
    endpoint = store.get_endpoint(session, endpoint_id, session.info.get(OWNER))
    if endpoint is None:
        raise ApiError(404, f"Webhook {endpoint_id} does not exist; GET /webhooks lists yours.")
    return endpoint


@router.post(
    "",
    status_code=201,
    summary="Register an endpoint: it receives a signed POST for each event",
    response_description="Created; the answer holds the signing secret, which is never shown again.",
)
def create_webhook(
    request: WebhookRequest, response: Response, database: DatabaseDep, settings: SettingsDep, caller: CallerDep
) -> WebhookCreated:
    policy = AddressPolicy.of(settings)
    try:
        policy.resolve_now(policy.target(request.url))
    except Refused as refused:
        error = FieldError("url", f"url: {refused}")
        raise ApiError(422, f"The request is invalid: {error}.", title="Invalid request", errors=[error]) from None
    endpoint = store.create_endpoint(database, request.url, list(request.events), caller.only_own, utc_now())
    response.headers["Location"] = f"/webhooks/{endpoint.id}"
    return WebhookCreated(**dict(WebhookSummary.from_row(endpoint)), secret=endpoint.secret)


@router.get("", summary="List your endpoints (without their secrets)")
def list_webhooks(session: ReadSession) -> WebhookList:
    rows = store.endpoints(session, session.info.get(OWNER))
    return WebhookList(items=[WebhookSummary.from_row(row) for row in rows])


@router.get("/{endpoint_id}", summary="An endpoint (without its secret)", responses=problem_responses(404))
def get_webhook(endpoint_id: int, session: ReadSession) -> WebhookSummary:
    return WebhookSummary.from_row(_find(session, endpoint_id))


@router.delete(
    "/{endpoint_id}",
    status_code=204,
    summary="Delete an endpoint and its undelivered messages",
    responses=problem_responses(404),
)
def delete_webhook(endpoint_id: int, database: DatabaseDep, caller: CallerDep) -> Response:
    if not store.delete_endpoint(database, endpoint_id, caller.only_own):
        raise ApiError(404, f"Webhook {endpoint_id} does not exist; GET /webhooks lists yours.")
    return Response(status_code=204)


@router.get(
    "/{endpoint_id}/deliveries",
    summary="An endpoint's messages, newest first, each with its attempts",
    responses=problem_responses(404),
)
def list_deliveries(
    endpoint_id: int,
    session: ReadSession,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=store.MAX_ENDPOINT_ID)] = 0,
) -> DeliveryPage:
    endpoint = _find(session, endpoint_id)
    rows, total = store.deliveries(session, endpoint.id, limit, offset)
    items = [Delivery.from_rows(message, attempts) for message, attempts in rows]
    return DeliveryPage(items=items, total=total, limit=limit, offset=offset)
