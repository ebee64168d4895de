"""/webhooks: register an endpoint for design and study events, list, read and delete it, and see its deliveries."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from dse_engine import FieldError
from service import links
from service.api.deps import SettingsDep, WebhooksDep
from service.db.types import utc_now
from service.errors import ApiError, problem_responses
from service.schemas.webhooks import Delivery, DeliveryPage, WebhookCreated, WebhookList, WebhookRequest, WebhookSummary
from service.store.base import MAX_ID
from service.webhooks.addresses import AddressPolicy, Refused

router = APIRouter(prefix="/webhooks", tags=["webhooks"], responses=problem_responses(422))


def _unknown(endpoint_id: int) -> ApiError:
    return ApiError(404, f"Webhook {endpoint_id} does not exist; GET /webhooks lists yours.")


@router.post(
    "",
    status_code=201,
    summary="Register an endpoint: it receives a signed POST for each event",
    response_description="Created; the answer holds the signing secret, which is never shown again.",
)
def create_webhook(
    request: WebhookRequest, response: Response, store: WebhooksDep, settings: SettingsDep
) -> WebhookCreated:
    policy = AddressPolicy.of(settings)
    try:
        policy.resolve_now(policy.target(request.url))
    except Refused as refused:
        error = FieldError("url", f"url: {refused}")
        raise ApiError(422, f"The request is invalid: {error}.", title="Invalid request", errors=[error]) from None
    endpoint = store.create(request.url, list(request.events), utc_now(), request.study_designs)
    response.headers["Location"] = links.webhook_path(endpoint.id)
    return WebhookCreated(**dict(WebhookSummary.of(endpoint)), secret=endpoint.secret)


@router.get("", summary="List your endpoints (without their secrets)")
def list_webhooks(store: WebhooksDep) -> WebhookList:
    return WebhookList(items=[WebhookSummary.of(endpoint) for endpoint in store.endpoints()])


@router.get("/{endpoint_id}", summary="An endpoint (without its secret)", responses=problem_responses(404))
def get_webhook(endpoint_id: int, store: WebhooksDep) -> WebhookSummary:
    endpoint = store.get(endpoint_id)
    if endpoint is None:
        raise _unknown(endpoint_id)
    return WebhookSummary.of(endpoint)


@router.delete(
    "/{endpoint_id}",
    status_code=204,
    summary="Delete an endpoint and its undelivered messages",
    responses=problem_responses(404),
)
def delete_webhook(endpoint_id: int, store: WebhooksDep) -> Response:
    if not store.delete(endpoint_id):
        raise _unknown(endpoint_id)
    return Response(status_code=204)


@router.get(
    "/{endpoint_id}/deliveries",
    summary="An endpoint's messages, newest first, each with its attempts",
    responses=problem_responses(404),
)
def list_deliveries(
    endpoint_id: int,
    store: WebhooksDep,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> DeliveryPage:
    found = store.deliveries(endpoint_id, limit, offset)
    if found is None:
        raise _unknown(endpoint_id)
    messages, total = found
    return DeliveryPage(items=[Delivery.of(message) for message in messages], total=total, limit=limit, offset=offset)
