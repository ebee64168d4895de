"""/designs/{id}/comparisons: the design against the estimators engineers know, on identical noise draws."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from sqlalchemy.orm import Session

from dse_engine import ComparisonOptions, ComparisonResult, FieldError, Gains, ProblemError, compare
from dse_engine.baselines.comparison import BUILT_IN
from dse_engine.io import plots
from service.api.deps import OWNER, ReadSession, SettingsDep
from service.api.files import IMAGE_MEDIA_TYPES, IMAGE_RESPONSE, Format, Height, Width
from service.api.lookups import find_design, stored_gains
from service.config import Settings
from service.db.models import Design
from service.errors import ApiError, problem_responses
from service.schemas.comparisons import Comparison, ComparisonRequest
from service.schemas.designs import has_gains
from service.store.repository import DesignRepository

router = APIRouter(prefix="/designs", tags=["comparisons"], responses=problem_responses(404, 409, 422))
STORED = "design:"


def _gain_sets(session: Session, design: Design, estimators: list[str]) -> dict[str, Gains]:
    """This design's gains as ``design``, and those of every ``design:<id>`` the request names.

    Another design must be of the same problem (system, nodes, graph) and have verified gains.
    """
    _, gains = stored_gains(session, design)
    gain_sets = {"design": gains}
    errors = []
    for k, name in enumerate(estimators):
        field = f"estimators[{k}]"
        if not name.startswith(STORED):
            if name not in (*BUILT_IN, "design"):
                known = ", ".join((*BUILT_IN, "design", "design:<id>"))
                errors.append(FieldError(field, f"{field}: unknown estimator '{name}'; known: {known}"))
            continue
        number = name.removeprefix(STORED)
        other = DesignRepository.get(session, int(number), session.info.get(OWNER)) if number.isdigit() else None
        if other is None:
            errors.append(FieldError(field, f"{field}: '{name}' names no design of yours"))
            continue
        if not has_gains(other):
            errors.append(FieldError(field, f"{field}: design {number} has no verified gains ({other.status})"))
            continue
        mine = {key: value for key, value in design.problem.items() if key != "options"}
        theirs = {key: value for key, value in other.problem.items() if key != "options"}
        if mine != theirs:
            errors.append(FieldError(field, f"{field}: design {number} solves another problem; compare like with like"))
            continue
        _, gain_sets[name] = stored_gains(session, other)
    if errors:
        raise ProblemError(errors)
    return gain_sets


def run_comparison(
    session: Session, design: Design, options: ComparisonOptions, settings: Settings
) -> ComparisonResult:
    problem, _ = stored_gains(session, design)
    try:
        return compare(
            problem, _gain_sets(session, design, options.estimators), options, limits=settings.stochastic_limits
        )
    except ProblemError as error:
        raise ApiError(
            422,
            f"The comparison request does not fit design {design.id}: {error}.",
            title="Invalid comparison request",
            errors=error.errors,
        ) from None


@router.post(
    "/{design_id}/comparisons",
    summary="Compare the design with the centralised, local and consensus Kalman filters and other designs",
    description="Every estimator runs on the same plant, noise and random draws (`seed`). `noise` defaults to"
    " the design's `options.noise`; a comparison needs noise. `kalman_consensus` is Olfati-Saber's Kalman"
    " consensus filter over the same graph, with `consensus_gain` ε (default 1/(1 + largest in-degree)).",
)
def compare_design(
    design_id: int, request: ComparisonRequest, session: ReadSession, settings: SettingsDep
) -> Comparison:
    design = find_design(session, design_id)
    result = run_comparison(session, design, ComparisonOptions.model_validate(request.model_dump()), settings)
    return Comparison(design_id=design.id, **dict(result))


@router.get(
    "/{design_id}/plots/comparison.{format}",
    summary="RMSE against time of each estimator (worst node, 5–95 % band), log scale",
    description="The comparison of `POST /designs/{id}/comparisons` with these parameters and the design's"
    " own noise (or `process_noise` and `measurement_noise`, each a variance σ² meaning σ²I).",
    response_class=Response,
    responses=IMAGE_RESPONSE,
)
def comparison_plot(
    design_id: int,
    format: Format,
    session: ReadSession,
    settings: SettingsDep,
    steps: Annotated[int, Query(ge=0)] = 200,
    runs: Annotated[int, Query(ge=1)] = 20,
    seed: Annotated[int, Query(ge=0)] = 0,
    estimators: Annotated[list[str] | None, Query(description="Repeat for each estimator.")] = None,
    link_loss: Annotated[float, Query(ge=0, lt=1)] = 0.0,
    consensus_gain: Annotated[float | None, Query(gt=0)] = None,
    process_noise: Annotated[float | None, Query(ge=0)] = None,
    measurement_noise: Annotated[float | None, Query(ge=0)] = None,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    design = find_design(session, design_id)
    values: dict = {
        "steps": steps,
        "runs": runs,
        "seed": seed,
        "link_loss": link_loss,
        "consensus_gain": consensus_gain,
    }
    if estimators:
        values["estimators"] = estimators
    if process_noise is not None or measurement_noise is not None:
        values["noise"] = {"process": process_noise or 0.0, "measurement": measurement_noise or 0.0}
    result = run_comparison(session, design, ComparisonOptions.model_validate(values), settings)
    title = f"Design {design.id} against the Kalman baselines"
    image = plots.comparison_plot(result, format=format.value, width=width, height=height, title=title)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])
