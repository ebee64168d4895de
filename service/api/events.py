"""Progress as server-sent events: ``GET /designs/{id}/events`` and ``GET /studies/{id}/events``.

No event log is stored. A stream reads the rows every ``DSE_EVENTS_POLL_SECONDS`` and derives
from them the events they imply, each with an id that follows from what it reports, so the same
event has the same id on every connection and a reconnect with ``Last-Event-ID`` gets exactly the
later ones. Ids only grow, because the states they encode only move forward:

- a design: in blocks of :data:`ATTEMPT_BLOCK` per attempt — the attempt's ``queued`` status is
  block + 0, ``running`` block + 1, history row ``index`` i block + 2 + i, and the final status
  the block's last id. A requeued design starts the next block.
- a study: ``queued`` 1, ``running`` 2, the k-th of its designs to end (by ``finished_at``) 2 + k,
  and the final status 3 + its number of designs.

A stream ends after the final ``status`` event; one that connects to a finished design or study
gets its events at once and ends.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Header
from fastapi.responses import StreamingResponse
from pydantic import BaseModel

from service.config import Settings
from service.schemas.designs import Iteration, StatusEvent
from service.schemas.studies import StudyDesignEvent, StudyStatusEvent
from service.status import Status
from service.store.repository import DesignStore
from service.store.studies import StudyStore

ATTEMPT_BLOCK = 1_000_000  # ids per attempt: far more than the history rows of one run
EVENT_STREAM = "text/event-stream"
KEEP_ALIVE = b": keep-alive\n\n"

LastEventId = Annotated[
    int | None,
    Header(ge=0, description="The id of the last event received: the stream resumes after it."),
]
EVENTS_DESCRIPTION = (
    "`Last-Event-ID` (sent by an EventSource when it reconnects) resumes after that event. The stream reads the"
    " database every `DSE_EVENTS_POLL_SECONDS` and ends after the final `status` event."
)
EVENTS_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "Server-sent events, one per history row and one per status change, each with an `id`"
        " that a reconnect sends back as `Last-Event-ID`. `event: iteration` carries a history row as"
        " `GET /designs/{id}/history` shows it; `event: status` carries `{id, status, outcome, attempt, has_gains,"
        " cancel_requested, message, error}` (for a study `{id, status, objective, designs, finished}`);"
        " a study also sends `event: design` with the summary of each of its designs that ends. Comments"
        " (`: keep-alive`) keep an idle connection open; the stream ends after the final `status` event.",
        # Before OpenAPI 3.2 the schema of an event stream describes each event.
        "content": {
            EVENT_STREAM: {
                "schema": {
                    "type": "object",
                    "required": ["id", "event", "data"],
                    "properties": {
                        "id": {"type": "string", "pattern": "^[0-9]+$"},
                        "event": {"type": "string", "enum": ["status", "iteration", "design"]},
                        "data": {"type": "string", "description": "The event's JSON document."},
                    },
                }
            }
        },
    }
}


@dataclass(frozen=True)
class Event:
    id: int
    kind: str  # the SSE event type: status, iteration or design
    data: BaseModel

    def encode(self) -> bytes:
        return f"id: {self.id}\nevent: {self.kind}\ndata: {self.data.model_dump_json()}\n\n".encode()


@dataclass(frozen=True)
class Snapshot:
    """The events the rows imply now, in id order, and whether nothing can follow them."""

    events: list[Event]
    final: bool


def design_snapshot(designs: DesignStore, design_id: int) -> Snapshot:
    """The events of the design as the store's caller sees it; none, and final, once it is gone."""
    found = designs.history(design_id)
    if found is None:
        return Snapshot([], final=True)
    design, rows = found
    block = design.attempt * ATTEMPT_BLOCK
    status = design.status
    rows = rows if status is not Status.QUEUED else []
    iterations = [Event(block + 2 + row.record.index, "iteration", Iteration.of(row)) for row in rows]
    position = {Status.QUEUED: 0, Status.RUNNING: 1}.get(status, ATTEMPT_BLOCK - 1)
    events = [*iterations, Event(block + position, "status", StatusEvent.of(design))]
    return Snapshot(sorted(events, key=lambda event: event.id), status.is_final())


def study_snapshot(studies: StudyStore, study_id: int) -> Snapshot:
    """The events of the study as the store's caller sees it; none, and final, once it is gone."""
    study = studies.get(study_id)
    if study is None:
        return Snapshot([], final=True)
    status = study.status
    ended = sorted(
        (design for design in study.designs if design.status.is_final()),
        key=lambda design: (design.finished_at or design.created_at, design.id),
    )
    designs = [Event(2 + k, "design", StudyDesignEvent.of(design)) for k, design in enumerate(ended, start=1)]
    position = {Status.QUEUED: 1, Status.RUNNING: 2}.get(status, 3 + len(study.designs))
    data = StudyStatusEvent(
        id=study.id, status=status, objective=study.objective, designs=len(study.designs), finished=len(ended)
    )
    events = [*designs, Event(position, "status", data)]
    return Snapshot(sorted(events, key=lambda event: event.id), status.is_final())


async def _stream(
    snapshot: Callable[[], Snapshot], after: int, poll_seconds: float, keepalive_seconds: float, retry_ms: int
) -> AsyncIterator[bytes]:
    yield f"retry: {retry_ms}\n\n".encode()  # how long a client waits before it reconnects
    quiet_since = time.monotonic()
    while True:
        current = await asyncio.to_thread(snapshot)  # the database is synchronous
        fresh = [event for event in current.events if event.id > after]
        for event in fresh:
            yield event.encode()
            after = event.id
        if current.final:
            return
        if fresh:
            quiet_since = time.monotonic()
        elif time.monotonic() - quiet_since >= keepalive_seconds:
            yield KEEP_ALIVE
            quiet_since = time.monotonic()
        await asyncio.sleep(poll_seconds)


def event_stream(snapshot: Callable[[], Snapshot], last_event_id: int | None, settings: Settings) -> StreamingResponse:
    """The events of ``snapshot`` with ids above ``last_event_id``, then those that follow, until the final one."""
    body = _stream(
        snapshot,
        -1 if last_event_id is None else last_event_id,
        settings.events_poll_seconds,
        settings.events_keepalive_seconds,
        settings.retry_after_seconds * 1000,
    )
    # no-cache and no proxy buffering: each event must reach the client when it is sent.
    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(body, media_type=EVENT_STREAM, headers=headers)
