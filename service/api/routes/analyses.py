"""/analyses: the engine's check of the paper's assumptions, answered at once."""

from __future__ import annotations

from fastapi import APIRouter

from dse_engine import AnalysisReport, ProblemDocument, analyze
from service.api.deps import SettingsDep
from service.errors import problem_responses

router = APIRouter(prefix="/analyses", tags=["analyses"], responses=problem_responses(422))


@router.post("", summary="Analyse a problem document (detectability, graph), synchronously")
def analyse_problem(document: ProblemDocument, settings: SettingsDep) -> AnalysisReport:
    return analyze(document.to_problem(settings.problem_limits)).to_document()
