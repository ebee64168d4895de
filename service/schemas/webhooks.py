"""/webhooks: an endpoint's request, the endpoint as listed (never its secret), and its deliveries."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from service import links
from service.store.records import DeliveryRecord, EndpointRecord, MessageStatus

Event = Literal["design.finished", "study.finished"]
STUDY_DESIGNS = (
    "Also send design.finished for each design of a study (the base problem's and one per candidate: dozens for"
    " one study). False by default: a study is announced once by study.finished, and its results list its designs."
)


class WebhookRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    url: str = Field(
        max_length=2048,
        description="An http(s) URL whose host is one of DSE_WEBHOOK_ALLOWED_HOSTS; it receives a signed POST"
        " per event.",
    )
    events: list[Event] = Field(min_length=1, description="The events to receive.")
    study_designs: bool = Field(False, description=STUDY_DESIGNS)

    @field_validator("events")
    @classmethod
    def _once_each(cls, events: list[Event]) -> list[Event]:
        return list(dict.fromkeys(events))

    @field_validator("study_designs")
    @classmethod
    def _with_design_finished(cls, study_designs: bool, info: ValidationInfo) -> bool:
        if study_designs and "design.finished" not in info.data.get("events", ["design.finished"]):
            raise ValueError("study_designs chooses which design.finished messages are sent; events does not list it")
        return study_designs


class WebhookLinks(BaseModel):
    self: str
    deliveries: str


class WebhookSummary(BaseModel):
    id: int
    url: str
    events: list[Event]
    study_designs: bool = Field(description=STUDY_DESIGNS)
    enabled: bool = Field(description="False once the endpoint answered 410 Gone: it receives nothing more.")
    disabled_reason: str | None = None
    created_at: datetime
    links: WebhookLinks

    @classmethod
    def of(cls, endpoint: EndpointRecord) -> WebhookSummary:
        return cls(
            id=endpoint.id,
            url=endpoint.url,
            events=list(endpoint.events),  # type: ignore[arg-type]
            study_designs=endpoint.study_designs,
            enabled=endpoint.enabled,
            disabled_reason=endpoint.disabled_reason,
            created_at=endpoint.created_at,
            links=WebhookLinks(**links.webhook_links(endpoint.id)),
        )


class WebhookCreated(WebhookSummary):
    secret: str = Field(
        description="`whsec_` + base64 of the signing key; shown in this answer only. Verify deliveries with it"
        " (e.g. `standardwebhooks.Webhook(secret).verify(body, headers)`)."
    )


class WebhookList(BaseModel):
    items: list[WebhookSummary]


class DeliveryAttempt(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    number: int
    attempted_at: datetime
    status_code: int | None = Field(None, description="The endpoint's HTTP status; None when no answer came.")
    error: str | None = Field(None, description="Why no answer came: a timeout, a connection error, a refused address.")
    seconds: float
    next_retry_at: datetime | None = Field(None, description="When the next attempt is due; None after the last one.")


class Delivery(BaseModel):
    id: str = Field(description="The message's `webhook-id`, the same on every attempt.")
    type: Event
    status: MessageStatus = Field(description="pending (retried at next_attempt_at), delivered or failed.")
    created_at: datetime
    next_attempt_at: datetime | None
    finished_at: datetime | None
    error: str | None = Field(None, description="Why the message failed for good.")
    attempts: list[DeliveryAttempt]

    @classmethod
    def of(cls, message: DeliveryRecord) -> Delivery:
        pending = message.status is MessageStatus.PENDING
        return cls(
            id=message.id,
            type=message.type,  # type: ignore[arg-type]
            status=message.status,
            created_at=message.created_at,
            next_attempt_at=message.next_attempt_at if pending else None,
            finished_at=message.finished_at,
            error=message.error,
            attempts=[DeliveryAttempt.model_validate(attempt) for attempt in message.attempts],
        )


class DeliveryPage(BaseModel):
    items: list[Delivery]
    total: int
    limit: int
    offset: int
