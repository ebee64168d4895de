"""The designs list and a design's page, with the fragments that keep them current."""

from __future__ import annotations

from enum import Enum
from typing import TypeVar, get_args
from urllib.parse import urlencode

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from dse_engine import Outcome
from dse_engine.model.options import Objective
from service.api.events import ATTEMPT_BLOCK
from service.api.lookups import find_design
from service.status import Status
from service.store.base import MAX_ID
from service.store.records import DesignRecord, RecordedIteration
from service.store.repository import DesignStore
from service.ui import charts, views
from service.ui.auth import UiDesigns
from service.ui.templating import page

router = APIRouter(prefix="/designs")
PAGE_SIZE = 50
E = TypeVar("E", bound=Enum)


def _choice(kind: type[E], text: str | None, label: str, problems: list[str]) -> E | None:
    """A filter's value, None for "any"; an unknown one is said on the page, not ignored."""
    if not text:
        return None
    try:
        return kind(text)
    except ValueError:
        problems.append(f"{label} {text!r} is not one of: {', '.join(str(item.value) for item in kind)}.")
        return None


def _study(text: str | None, problems: list[str]) -> int | None:
    if not text:
        return None
    if text.isdigit() and 1 <= int(text) <= MAX_ID:
        return int(text)
    problems.append(f"Study {text!r} is not a study id (a positive whole number).")
    return None


@router.get("", response_class=HTMLResponse)
def designs_list(
    request: Request,
    designs: UiDesigns,
    status: str | None = None,
    outcome: str | None = None,
    objective: str | None = None,
    study: str | None = None,
    page_number: int = 1,
) -> HTMLResponse:
    problems: list[str] = []
    chosen_status = _choice(Status, status, "Status", problems)
    chosen_outcome = _choice(Outcome, outcome, "Outcome", problems)
    chosen_objective = objective if objective in OBJECTIVES else None
    if objective and chosen_objective is None:
        problems.append(f"Objective {objective!r} is not one of: {', '.join(OBJECTIVES)}.")
    study_id = _study(study, problems)
    page_number = max(1, min(page_number, MAX_ID // PAGE_SIZE))
    offset = (page_number - 1) * PAGE_SIZE
    records, total = designs.page(
        chosen_status,
        PAGE_SIZE,
        offset,
        chosen_outcome.value if chosen_outcome else None,
        study_id=study_id,
        objective=chosen_objective,
    )
    chosen = {"status": status or "", "outcome": outcome or "", "objective": objective or "", "study": study or ""}
    kept = {key: value for key, value in chosen.items() if value}

    def link(number: int) -> str:
        return f"{request.url.path}?{urlencode({**kept, 'page_number': number})}"

    return page(
        request,
        "designs.html",
        rows=[views.Row.of(record) for record in records],
        total=total,
        first=offset + 1,
        last=offset + len(records),
        previous=link(page_number - 1) if page_number > 1 else None,
        next=link(page_number + 1) if offset + len(records) < total else None,
        filters=[
            ("status", "Status", [item.value for item in Status]),
            ("outcome", "Outcome", [item.value for item in Outcome]),
            ("objective", "Objective", list(OBJECTIVES)),
        ],
        chosen=chosen,
        problem=" ".join(problems),
    )


OBJECTIVES: tuple[str, ...] = get_args(Objective)


@router.get("/{design_id}/row", response_class=HTMLResponse)
def design_row(request: Request, design_id: int, designs: UiDesigns) -> HTMLResponse:
    """One row of the list, polled while its design is unfinished; a finished row stops polling."""
    return page(request, "_design_row.html", row=views.Row.of(find_design(designs, design_id)))


def convergence_svg(history: list[RecordedIteration]) -> str:
    rows = [row.record for row in history]
    return charts.line_chart(
        "ρ(S) of each recorded program",
        [charts.Series("ρ(S)", [row.spectral_radius for row in rows])],
        x_label="k",
        reference=1.0,
        reference_label="ρ = 1: stable below",
        x_start=rows[0].index if rows else 0,
    )


@router.get("/{design_id}/convergence", response_class=HTMLResponse)
def convergence(design_id: int, designs: UiDesigns) -> HTMLResponse:
    found = designs.history(design_id)
    if found is None:
        find_design(designs, design_id)  # the 404
    return HTMLResponse(convergence_svg(found[1] if found else []))


def design_context(designs: DesignStore, design: DesignRecord) -> dict[str, object]:
    """What the design page and its live fragments show: the record, its history and the figures derived."""
    found = designs.history(design.id)
    history = found[1] if found else []
    return {
        "design": design,
        "history": [row.record for row in history],
        "convergence": convergence_svg(history),
        "verdict": views.verdict(design),
        "node_chart": views.node_chart(design),
        "noise": bool((design.problem.get("options") or {}).get("noise")),
        "status": design,
        "after": _last_event_shown(design, history),
    }


def _last_event_shown(design: DesignRecord, history: list[RecordedIteration]) -> int:
    """The id (service.api.events) of the last event the page shows, so that the stream sends only what follows."""
    block = design.attempt * ATTEMPT_BLOCK
    if history and design.status is not Status.QUEUED:
        return block + 2 + history[-1].record.index
    return block + (0 if design.status is Status.QUEUED else 1)


@router.get("/{design_id}", response_class=HTMLResponse)
def design_page(request: Request, design_id: int, designs: UiDesigns) -> HTMLResponse:
    design = find_design(designs, design_id)
    return page(
        request,
        "design.html",
        graph=views.graph_svg(design.problem),
        glance=views.glance(design.problem),
        **design_context(designs, design),
    )


@router.get("/{design_id}/results", response_class=HTMLResponse)
def design_results(request: Request, design_id: int, designs: UiDesigns) -> HTMLResponse:
    """The lower part of a finished design's page, loaded when the live page sees the design end."""
    return page(request, "_results.html", **design_context(designs, find_design(designs, design_id)))
