"""The one owner of the webhook tables (endpoints, the outbox of messages, and their attempts): :class:`WebhookStore`.

:func:`enqueue_final` runs inside the transaction that makes a design final (the design store calls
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
from typing import Any

from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from service import links
from service.db.models import Design, Study, WebhookAttempt, WebhookEndpoint, WebhookMessage
from service.status import Status
from service.store.base import Store
from service.store.records import DeliveryRecord, EndpointRecord, MessageStatus, study_status
from service.webhooks.signing import new_message_id, new_secret

DESIGN_FINISHED = "design.finished"
STUDY_FINISHED = "study.finished"
EVENTS = (DESIGN_FINISHED, STUDY_FINISHED)


# The outbox


def _receivers(session: Session, owner: str | None, event: str, of_study: bool) -> list[WebhookEndpoint]:
    """The enabled endpoints that see ``owner``'s designs and take ``event``; for the ``design.finished`` of a
    study's design (``of_study``), only those that asked for them (``study_designs``).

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
    return [endpoint for endpoint in rows if event in endpoint.events and (endpoint.study_designs or not of_study)]


def _add_messages(
    session: Session,
    event: str,
    owner: str | None,
    data: dict[str, Any],
    now: datetime,
    due: datetime,
    of_study: bool = False,
) -> None:
    body = json.dumps({"type": event, "timestamp": now.isoformat(), "data": data}, separators=(",", ":"))
    for endpoint in _receivers(session, owner, event, of_study):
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
    ``design.finished`` (for a study's design, to the endpoints that asked for them), and ``study.finished``
    when it was the last unfinished design of a study."""
    design = session.execute(
        select(Design.status, Design.outcome, Design.owner, Design.study_id).where(Design.id == design_id)
    ).one()
    data = {"id": design_id, "status": design.status, "outcome": design.outcome, "links": links.design_links(design_id)}
    _add_messages(session, DESIGN_FINISHED, design.owner, data, now, now, of_study=design.study_id is not None)
    if design.study_id is None:
        return
    # The study's row lock orders the transactions that end its designs: the last to commit sees
    # every other design final, so exactly one of them writes study.finished.
    study = session.get(Study, design.study_id, with_for_update=True, populate_existing=True)
    if study is None:
        return
    designs = session.execute(select(Design.status, Design.attempt).where(Design.study_id == study.id)).all()
    status = study_status(study.cancel_requested, ((Status(row.status), row.attempt) for row in designs))
    if not status.is_final():
        return
    data = {"id": study.id, "status": status.value, "links": links.study_links(study.id)}
    _add_messages(session, STUDY_FINISHED, study.owner, data, now, now)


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


class WebhookStore(Store):
    """Every statement on the webhook tables; the caller's endpoints only (an endpoint made without
    API keys has no owner and is every caller's)."""

    # Endpoints

    def create(self, url: str, events: list[str], now: datetime, study_designs: bool = False) -> EndpointRecord:
        """A new enabled endpoint of the caller's, with a new signing secret."""
        with self._writing() as session:
            endpoint = WebhookEndpoint(
                url=url,
                events=events,
                study_designs=study_designs,
                secret=new_secret(),
                owner=self.caller.only_own,
                enabled=True,
                created_at=now,
            )
            session.add(endpoint)
            session.flush()
            return EndpointRecord.from_row(endpoint)

    def get(self, endpoint_id: int) -> EndpointRecord | None:
        """The endpoint, or None; None also when another API key made it."""
        with self._reading() as session:
            endpoint = self._row(session, WebhookEndpoint, endpoint_id)
            return None if endpoint is None else EndpointRecord.from_row(endpoint)

    def endpoints(self) -> list[EndpointRecord]:
        mine = [] if (owner := self.caller.only_own) is None else [WebhookEndpoint.owner == owner]
        with self._reading() as session:
            rows = session.scalars(select(WebhookEndpoint).where(*mine).order_by(WebhookEndpoint.id)).all()
            return [EndpointRecord.from_row(row) for row in rows]

    def delete(self, endpoint_id: int) -> bool:
        """Delete the endpoint with its messages; False when there is none (of the caller's)."""
        with self._writing() as session:
            endpoint = self._row(session, WebhookEndpoint, endpoint_id)
            if endpoint is None:
                return False
            session.delete(endpoint)  # its messages and attempts go by ON DELETE CASCADE
            return True

    def deliveries(self, endpoint_id: int, limit: int, offset: int) -> tuple[list[DeliveryRecord], int] | None:
        """The endpoint's messages newest first, each with its attempts in order, and how many it has;
        None when there is no such endpoint (of the caller's)."""
        condition = WebhookMessage.endpoint_id == endpoint_id
        with self._reading() as session:
            if self._row(session, WebhookEndpoint, endpoint_id) is None:
                return None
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
            return [DeliveryRecord.from_row(message, attempts[message.id]) for message in messages], total

    # Delivering

    def claim_due(self, now: datetime, limit: int, lease: timedelta) -> list[Claimed]:
        """Take up to ``limit`` due messages of enabled endpoints, each due again after ``lease`` unless recorded."""
        with self._reading() as session:
            # A cheap read first: every service process polls, and BEGIN IMMEDIATE would take SQLite's write lock.
            if session.scalar(_due(now).with_only_columns(WebhookMessage.id).limit(1)) is None:
                return []
        with self._writing() as session:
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

    def record_attempt(self, message: Claimed, attempt: Attempt, now: datetime) -> bool:
        """Store the attempt and its message's new state; False when the claim was lost (another process took it)."""
        final = attempt.ends is not MessageStatus.PENDING
        with self._writing() as session:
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
