"""The one owner of the webhook tables: endpoints, the outbox of messages, and their attempts.

:func:`enqueue_final` runs inside the transaction that makes a design final (the repository calls
it there), so a message exists exactly when its event happened, whatever becomes of the process
afterwards: delivery is at least once. The delivery loop claims due messages (``FOR UPDATE SKIP
LOCKED`` on PostgreSQL; SQLite's ``BEGIN IMMEDIATE`` serialises claimers), and a claim pushes the
message's due time past the attempt's timeout, so that a process that died mid-send leaves it due
again. An attempt is recorded by a compare-and-set on the claim: a late process never overwrites it.
"""

from __future__ import annotations

import json
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum
from typing import Any

from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from service.db.database import Database
from service.db.models import Design, Study, WebhookAttempt, WebhookEndpoint, WebhookMessage
from service.schemas.designs import Links
from service.schemas.studies import StudyLinks
from service.status import UNFINISHED, Status
from service.webhooks.signing import new_message_id, new_secret

DESIGN_FINISHED = "design.finished"
STUDY_FINISHED = "study.finished"
EVENTS = (DESIGN_FINISHED, STUDY_FINISHED)
MAX_ENDPOINT_ID = 2**31 - 1


class MessageStatus(StrEnum):
    PENDING = "pending"  # due at next_attempt_at
    DELIVERED = "delivered"  # a 2xx answered
    FAILED = "failed"  # every attempt failed, or the endpoint answered 410 Gone


# Endpoints


def create_endpoint(
    database: Database, url: str, events: list[str], owner: str | None, now: datetime
) -> WebhookEndpoint:
    with database.writing() as session:
        endpoint = WebhookEndpoint(
            url=url, events=events, secret=new_secret(), owner=owner, enabled=True, created_at=now
        )
        session.add(endpoint)
        session.flush()
        return endpoint


def _mine(owner: str | None) -> list[Any]:
    return [] if owner is None else [WebhookEndpoint.owner == owner]


def get_endpoint(session: Session, endpoint_id: int, owner: str | None) -> WebhookEndpoint | None:
    """The endpoint, or None; with ``owner``, None also when another API key made it."""
    if not 1 <= endpoint_id <= MAX_ENDPOINT_ID:
        return None
    endpoint = session.get(WebhookEndpoint, endpoint_id)
    if endpoint is None or (owner is not None and endpoint.owner != owner):
        return None
    return endpoint


def endpoints(session: Session, owner: str | None) -> list[WebhookEndpoint]:
    return list(session.scalars(select(WebhookEndpoint).where(*_mine(owner)).order_by(WebhookEndpoint.id)).all())


def delete_endpoint(database: Database, endpoint_id: int, owner: str | None) -> bool:
    """Delete the endpoint with its messages; False when there is none (of ``owner``'s)."""
    with database.writing() as session:
        endpoint = get_endpoint(session, endpoint_id, owner)
        if endpoint is None:
            return False
        session.delete(endpoint)  # its messages and attempts go by ON DELETE CASCADE
        return True


def deliveries(
    session: Session, endpoint_id: int, limit: int, offset: int
) -> tuple[list[tuple[WebhookMessage, list[WebhookAttempt]]], int]:
    """The endpoint's messages newest first, each with its attempts in order, and how many it has."""
    condition = WebhookMessage.endpoint_id == endpoint_id
    messages = session.scalars(
        select(WebhookMessage)
        .where(condition)
        .order_by(WebhookMessage.created_at.desc(), WebhookMessage.id)
        .limit(limit)
        .offset(offset)
    ).all()
    attempts: dict[str, list[WebhookAttempt]] = {message.id: [] for message in messages}
    if attempts:
        query = select(WebhookAttempt).where(WebhookAttempt.message_id.in_(list(attempts)))
        for attempt in session.scalars(query.order_by(WebhookAttempt.number)).all():
            attempts[attempt.message_id].append(attempt)
    total = session.scalar(select(func.count()).select_from(WebhookMessage).where(condition)) or 0
    return [(message, attempts[message.id]) for message in messages], total


# The outbox


def _receivers(session: Session, owner: str | None, event: str) -> list[WebhookEndpoint]:
    """The enabled endpoints that see ``owner``'s designs and take ``event``.

    An endpoint made with an API key sees that key's designs; one made without keys (owner NULL)
    sees the designs submitted without keys, never a key's.
    """
    keyless = owner is None or owner.startswith("host:")
    seen_by = (
        or_(WebhookEndpoint.owner == owner, WebhookEndpoint.owner.is_(None))
        if keyless
        else (WebhookEndpoint.owner == owner)
    )
    rows = session.scalars(select(WebhookEndpoint).where(WebhookEndpoint.enabled.is_(True), seen_by)).all()
    return [endpoint for endpoint in rows if event in endpoint.events]


def _add_messages(
    session: Session, event: str, owner: str | None, data: dict[str, Any], now: datetime, due: datetime
) -> None:
    body = json.dumps({"type": event, "timestamp": now.isoformat(), "data": data}, separators=(",", ":"))
    for endpoint in _receivers(session, owner, event):
        session.add(
            WebhookMessage(
                id=new_message_id(),
                endpoint_id=endpoint.id,
                type=event,
                body=body,
                status=MessageStatus.PENDING.value,
                attempts=0,
                next_attempt_at=due,
                created_at=now,
            )
        )


def enqueue_final(session: Session, design_id: int, now: datetime) -> None:
    """Write the messages of a design that has just become final, in the transaction that made it so:
    ``design.finished``, and ``study.finished`` when it was the last unfinished design of a study."""
    design = session.execute(
        select(Design.status, Design.outcome, Design.owner, Design.study_id).where(Design.id == design_id)
    ).one()
    data = {"id": design_id, "status": design.status, "outcome": design.outcome, "links": Links.of(design_id)}
    _add_messages(session, DESIGN_FINISHED, design.owner, _jsonable(data), now, now)
    if design.study_id is None:
        return
    # The study's row lock orders the transactions that end its designs: the last to commit sees
    # every other design final, so exactly one of them writes study.finished.
    study = session.get(Study, design.study_id, with_for_update=True, populate_existing=True)
    unfinished = session.scalar(
        select(func.count())
        .select_from(Design)
        .where(Design.study_id == design.study_id, Design.status.in_(UNFINISHED))
    )
    if study is None or unfinished:
        return
    status = Status.CANCELLED if study.cancel_requested else Status.SUCCEEDED  # as service.store.studies.status
    links = StudyLinks.of(study.id)
    _add_messages(
        session, STUDY_FINISHED, study.owner, _jsonable({"id": study.id, "status": status, "links": links}), now, now
    )


def _jsonable(data: dict[str, Any]) -> dict[str, Any]:
    return {key: value.model_dump() if hasattr(value, "model_dump") else value for key, value in data.items()}


# Delivering


@dataclass(frozen=True)
class Claimed:
    """A message taken by one delivery loop for one attempt."""

    id: str
    claim: str
    number: int  # this attempt's number, 1 for the first
    endpoint_id: int
    url: str
    secret: str
    body: bytes


def claim_due(database: Database, now: datetime, limit: int, lease: timedelta) -> list[Claimed]:
    """Take up to ``limit`` due messages of enabled endpoints, each due again after ``lease`` unless recorded."""
    with database.reading() as session:
        # A cheap read first: every service process polls, and BEGIN IMMEDIATE would take SQLite's write lock.
        if session.scalar(_due(now).with_only_columns(WebhookMessage.id).limit(1)) is None:
            return []
    with database.writing() as session:
        messages = session.scalars(
            _due(now)
            .order_by(WebhookMessage.next_attempt_at)
            .limit(limit)
            .with_for_update(skip_locked=True, of=WebhookMessage)
        ).all()
        claimed = []
        for message in messages:
            token = secrets.token_hex(8)
            session.execute(
                update(WebhookMessage)
                .where(WebhookMessage.id == message.id)
                .values(claim=token, next_attempt_at=now + lease)
                .execution_options(synchronize_session=False)
            )
            endpoint = session.get(WebhookEndpoint, message.endpoint_id)
            assert endpoint is not None  # a message is deleted with its endpoint
            claimed.append(
                Claimed(
                    message.id,
                    token,
                    message.attempts + 1,
                    endpoint.id,
                    endpoint.url,
                    endpoint.secret,
                    message.body.encode(),
                )
            )
        return claimed


def _due(now: datetime) -> Any:
    return (
        select(WebhookMessage)
        .join(WebhookEndpoint, WebhookEndpoint.id == WebhookMessage.endpoint_id)
        .where(
            WebhookMessage.status == MessageStatus.PENDING.value,
            WebhookMessage.next_attempt_at <= now,
            WebhookEndpoint.enabled.is_(True),
        )
    )


@dataclass(frozen=True)
class Attempt:
    """What one attempt found, and what becomes of its message."""

    attempted_at: datetime
    seconds: float
    status_code: int | None
    error: str | None
    ends: MessageStatus  # PENDING: it is retried at next_retry_at
    next_retry_at: datetime | None = None
    disable_endpoint: bool = False  # the endpoint answered 410 Gone


def record_attempt(database: Database, message: Claimed, attempt: Attempt, now: datetime) -> bool:
    """Store the attempt and its message's new state; False when the claim was lost (another process took it)."""
    final = attempt.ends is not MessageStatus.PENDING
    with database.writing() as session:
        result = session.execute(
            update(WebhookMessage)
            .where(
                WebhookMessage.id == message.id,
                WebhookMessage.claim == message.claim,
                WebhookMessage.status == MessageStatus.PENDING.value,
            )
            .values(
                status=attempt.ends.value,
                attempts=message.number,
                claim=None,
                next_attempt_at=attempt.next_retry_at,
                finished_at=now if final else None,
                error=(attempt.error or f"HTTP {attempt.status_code}")
                if attempt.ends is MessageStatus.FAILED
                else None,
            )
            .execution_options(synchronize_session=False)
        )
        if result.rowcount != 1:
            return False
        session.add(
            WebhookAttempt(
                message_id=message.id,
                number=message.number,
                attempted_at=attempt.attempted_at,
                status_code=attempt.status_code,
                error=attempt.error,
                seconds=attempt.seconds,
                next_retry_at=attempt.next_retry_at,
            )
        )
        if attempt.disable_endpoint:
            reason = f"Disabled at {now.isoformat()}: the endpoint answered 410 Gone to message {message.id}."
            session.execute(
                update(WebhookEndpoint)
                .where(WebhookEndpoint.id == message.endpoint_id)
                .values(enabled=False, disabled_reason=reason)
            )
            session.execute(
                update(WebhookMessage)
                .where(
                    WebhookMessage.endpoint_id == message.endpoint_id,
                    WebhookMessage.status == MessageStatus.PENDING.value,
                )
                .values(status=MessageStatus.FAILED.value, finished_at=now, next_attempt_at=None, error=reason)
                .execution_options(synchronize_session=False)
            )
        return True
