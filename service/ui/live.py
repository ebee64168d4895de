"""A design's live progress for its page: the API's event stream (service.api.events), each event as the HTML
that htmx's SSE extension swaps in — a history row, the status line, and at the end the verdict."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse

from service.api import events
from service.api.deps import SettingsDep
from service.api.lookups import find_design
from service.store.repository import DesignStore
from service.ui.auth import UiDesigns
from service.ui.pages import design_context
from service.ui.templating import fragment

router = APIRouter(prefix="/designs")


@dataclass(frozen=True)
class HtmlEvent:
    id: int
    kind: str  # iteration, status, or final: the verdict that replaces the progress
    html: str

    def encode(self) -> bytes:
        lines = "".join(f"data: {line}\n" for line in self.html.splitlines() or [""])
        return f"id: {self.id}\nevent: {self.kind}\n{lines}\n".encode()


def _as_html(request: Request, designs: DesignStore, design_id: int) -> events.Snapshot:
    """The API's snapshot of the design, each event rendered; the final status as the whole verdict."""
    snapshot = events.design_snapshot(designs, design_id)
    rendered = []
    for event in snapshot.events:
        if event.kind == "iteration":
            rendered.append(HtmlEvent(event.id, "iteration", fragment(request, "_iteration.html", row=event.data)))
        elif snapshot.final and event is snapshot.events[-1]:
            design = designs.get(design_id)
            if design is not None:
                html = fragment(request, "_verdict.html", live=True, **design_context(designs, design))
                rendered.append(HtmlEvent(event.id, "final", html))
        else:
            html = fragment(request, "_status_event.html", status=event.data)
            rendered.append(HtmlEvent(event.id, "status", html))
    return events.Snapshot(rendered, snapshot.final)  # type: ignore[arg-type]


@router.get("/{design_id}/events")
def design_events(
    request: Request,
    design_id: int,
    designs: UiDesigns,
    settings: SettingsDep,
    after: int | None = None,
    last_event_id: events.LastEventId = None,
) -> StreamingResponse:
    """The events after ``Last-Event-ID`` (a reconnect) or else ``after`` (the last the page was rendered with)."""
    find_design(designs, design_id)
    resume = last_event_id if last_event_id is not None else after
    return events.event_stream(partial(_as_html, request, designs, design_id), resume, settings)
