"""/designs/{id}/comparisons: the design against the estimators engineers know, on identical noise draws."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Response
from pydantic import ValidationError

from dse_engine import ComparisonOptions, ComparisonResult, FieldError, Gains, ProblemError, compare
from dse_engine.baselines.comparison import BUILT_IN
from dse_engine.io import plots
from dse_engine.model.document import errors_from_validation
from service.api.deps import DesignsDep, SettingsDep
from service.api.files import IMAGE_MEDIA_TYPES, IMAGE_RESPONSE, Format, Height, Width
from service.api.lookups import find_design, stored_gains
from service.config import Settings
from service.errors import ApiError, problem_responses, summary
from service.schemas.comparisons import Comparison, ComparisonRequest
from service.store.records import DesignRecord
from service.store.repository import DesignStore

router = APIRouter(prefix="/designs", tags=["comparisons"], responses=problem_responses(404, 409, 422))
STORED = "design:"


def _gain_sets(designs: DesignStore, design: DesignRecord, estimators: list[str]) -> dict[str, Gains]:
    """This design's gains as ``design``, and those of every ``design:<id>`` the request names.

    Another design must be of the same problem (system, nodes, graph) and have verified gains.
    """
    _, gains = stored_gains(designs, design)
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
        other = designs.get(int(number)) if number.isdigit() else None
        if other is None:
            errors.append(FieldError(field, f"{field}: '{name}' names no design of yours"))
            continue
        if not other.has_gains:
            errors.append(FieldError(field, f"{field}: design {number} has no verified gains ({other.status})"))
            continue
        mine = {key: value for key, value in design.problem.items() if key != "options"}
        theirs = {key: value for key, value in other.problem.items() if key != "options"}
        if mine != theirs:
            errors.append(FieldError(field, f"{field}: design {number} solves another problem; compare like with like"))
            continue
        _, gain_sets[name] = stored_gains(designs, other)
    if errors:
        raise ProblemError(errors)
    return gain_sets


def run_comparison(
    designs: DesignStore, design: DesignRecord, options: ComparisonOptions, settings: Settings
) -> ComparisonResult:
    problem, _ = stored_gains(designs, design)
    try:
        return compare(
            problem, _gain_sets(designs, design, options.estimators), options, limits=settings.stochastic_limits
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
    design_id: int, request: ComparisonRequest, designs: DesignsDep, settings: SettingsDep
) -> Comparison:
    design = find_design(designs, design_id)
    result = run_comparison(designs, design, ComparisonOptions.model_validate(request.model_dump()), settings)
    return Comparison(design_id=design.id, **dict(result))


# The plot's own defaults: a picture wants a short horizon and enough runs for its 5–95 % band.
PLOT_STEPS, PLOT_RUNS = 200, 20


def _described(name: str, more: str = "") -> str:
    """The description of the POST body's field ``name``, for the query parameter of the same name."""
    return f"{ComparisonRequest.model_fields[name].description}{more}"


def comparison_query(
    steps: Annotated[int, Query(description=_described("steps", f" Default {PLOT_STEPS}."))] = PLOT_STEPS,
    runs: Annotated[int, Query(description=_described("runs", f" Default {PLOT_RUNS}."))] = PLOT_RUNS,
    seed: Annotated[int, Query(description=_described("seed"))] = 0,
    estimators: Annotated[
        list[str] | None, Query(description=_described("estimators", " Repeat for each estimator."))
    ] = None,
    link_loss: Annotated[
        str | None,
        Query(description=_described("link_loss", ' In JSON: `0.1` or `{"1->2": 0.1}`.')),
    ] = None,
    consensus_gain: Annotated[float | None, Query(description=_described("consensus_gain"))] = None,
    noise: Annotated[
        str | None,
        Query(description=_described("noise", ' In JSON, as in the body: `{"process": 0.01, "measurement": 0.1}`.')),
    ] = None,
) -> ComparisonOptions:
    """The parameters of ``POST /designs/{id}/comparisons`` from the query string, checked as the body is:
    the same names, and ``noise`` and ``link_loss``, which may be objects in the body, as JSON. What the
    body's model refuses is a 422 naming ``query.<field>``; what the comparison refuses, named as for the body."""
    given = {"steps": steps, "runs": runs, "seed": seed, "estimators": estimators, "consensus_gain": consensus_gain}
    values: dict[str, Any] = {name: value for name, value in given.items() if value is not None}
    errors = []
    for name, text in (("noise", noise), ("link_loss", link_loss)):
        if text is None:
            continue
        try:
            values[name] = json.loads(text)
        except json.JSONDecodeError as error:
            errors.append(FieldError(f"query.{name}", f"query.{name} is not JSON ({error}): {_described(name)}"))
    try:
        request = ComparisonRequest.model_validate(values)
    except ValidationError as error:
        errors += [
            FieldError(f"query.{item.field}", f"query.{item.message}")
            for item in errors_from_validation(error, ComparisonRequest)
        ]
    if errors:
        detail = f"The comparison parameters are invalid: {summary(errors)}."
        raise ApiError(422, detail, title="Invalid comparison request", errors=errors)
    return ComparisonOptions.model_validate(request.model_dump())


@router.get(
    "/{design_id}/plots/comparison.{format}",
    summary="RMSE against time of each estimator (worst node, 5–95 % band), log scale",
    description="The comparison of `POST /designs/{id}/comparisons` with the same parameters, named and"
    " checked as in its body; `noise` and `link_loss` are JSON here. Only the defaults differ:"
    f" `steps` {PLOT_STEPS} and `runs` {PLOT_RUNS}. `noise` defaults to the design's `options.noise`.",
    response_class=Response,
    responses=IMAGE_RESPONSE,
)
def comparison_plot(
    design_id: int,
    format: Format,
    designs: DesignsDep,
    settings: SettingsDep,
    options: Annotated[ComparisonOptions, Depends(comparison_query)],
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    design = find_design(designs, design_id)
    result = run_comparison(designs, design, options, settings)
    title = f"Design {design.id} against the Kalman baselines"
    image = plots.comparison_plot(result, format=format.value, width=width, height=height, title=title)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])
