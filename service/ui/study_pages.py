"""The studies list and a study's page: its progress, the ranking as a table and a chart, and the recommended
change drawn on the graph. The ranking is the API's (service.studies.answer), not recomputed."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from dse_engine import StudyDocument
from dse_engine.studies.study import CandidateResult, objective_figure
from service import studies
from service.errors import ApiError
from service.ui import charts, views
from service.ui.auth import UiStudies
from service.ui.templating import page

router = APIRouter(prefix="/studies")
PAGE_SIZE = 50
CHART_CANDIDATES = 10  # the chart shows the best ones; the table shows all


def change_label(result: CandidateResult) -> str:
    change = result.change
    if change.kind in ("add_edge", "remove_edge"):
        return f"{change.kind.replace('_', ' ')} {change.source}→{change.target}"
    return f"{change.kind.replace('_', ' ')} at {change.node}"


def _short_label(result: CandidateResult) -> str:
    """A change in a few characters, for a chart's axis: +1→3, −2→4, +s4, −s4."""
    change = result.change
    sign = "+" if change.kind.startswith("add") else "−"
    return f"{sign}{change.source}→{change.target}" if "edge" in change.kind else f"{sign}s{change.node}"


def _highlight(result: CandidateResult | None) -> charts.Highlight | None:
    if result is None:
        return None
    change = result.change
    if change.kind in ("add_edge", "remove_edge"):
        return charts.Highlight(change.kind, source=change.source, target=change.target)
    return charts.Highlight(change.kind, node=change.node)


@router.get("", response_class=HTMLResponse)
def studies_list(request: Request, store: UiStudies, page_number: int = 1) -> HTMLResponse:
    page_number = max(1, page_number)
    offset = (page_number - 1) * PAGE_SIZE
    records, total = store.page(PAGE_SIZE, offset)
    return page(
        request,
        "studies.html",
        studies=records,
        total=total,
        previous=page_number - 1 if page_number > 1 else None,
        next=page_number + 1 if offset + len(records) < total else None,
    )


def _ranking_chart(document: StudyDocument, lossy: bool) -> str:
    """The figure the study ranks by (ρ(S) for objective feasible, which ranks by feasibility and floors)."""
    ranked = document.results[:CHART_CANDIDATES]
    name = objective_figure(ranked[0], document.objective, lossy)[0] if ranked else ""
    values = [
        objective_figure(result, document.objective, lossy)[1] if name else result.spectral_radius for result in ranked
    ]
    figure = name or "ρ(S)"
    series = [charts.Series(figure, values)]
    labels = [_short_label(result) for result in ranked]
    which = f"the {len(ranked)} best candidates" if len(document.results) > len(ranked) else "each candidate"
    return charts.bar_chart(f"{figure} of {which}, best first", labels, series, log=None)


@router.get("/{study_id}", response_class=HTMLResponse)
def study_page(request: Request, study_id: int, store: UiStudies) -> HTMLResponse:
    study = store.get(study_id)
    if study is None:  # with API keys, also another key's study: as the API answers
        raise ApiError(404, f"Study {study_id} does not exist; GET /studies lists the studies.")
    document, failed = studies.answer(study)
    lossy = (study.problem.get("options") or {}).get("link_loss") is not None
    return page(
        request,
        "study.html",
        study=study,
        document=document,
        failed=failed,
        labels=[change_label(result) for result in document.results],
        chart=_ranking_chart(document, lossy),
        graph=views.graph_svg(study.problem, _highlight(document.best)),
        recommended=change_label(document.best) if document.best else None,
    )
