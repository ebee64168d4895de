"""/analyses: the engine's check of the paper's assumptions, answered at once."""

from __future__ import annotations

from fastapi import APIRouter

from dse_engine import ProblemDocument, analyze
from service.api.deps import SettingsDep
from service.errors import problem_responses
from service.schemas import Analysis

router = APIRouter(prefix="/analyses", tags=["analyses"], responses=problem_responses(422))


@router.post("", summary="Analyse a problem document (detectability, graph), synchronously")
def analyse_problem(document: ProblemDocument, settings: SettingsDep) -> Analysis:
    return Analysis.model_validate(analyze(document.to_problem(settings.limits)).to_dict())
