"""Files and pictures of a design: its gains for MATLAB and NumPy, plots of its convergence and of its errors.

The gains route itself lives with the other design routes (``GET /designs/{id}/gains``);
its ``format`` other than ``json`` is answered by :func:`gains_file`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Response

from dse_engine import ExportError, FieldError, Gains, Problem, gains_to_mat, gains_to_npz, simulate
from dse_engine.io import plots
from service.api import views
from service.api.deps import ReadSession, SettingsDep
from service.db.models import Design
from service.errors import ApiError, problem_responses
from service.store import designs, results


class GainsFormat(StrEnum):
    JSON = "json"
    NPZ = "npz"
    MAT = "mat"


class ImageFormat(StrEnum):
    PNG = "png"
    SVG = "svg"


GAINS_MEDIA_TYPES = {GainsFormat.NPZ: "application/x-npz", GainsFormat.MAT: "application/x-matlab-data"}
IMAGE_MEDIA_TYPES = {ImageFormat.PNG: "image/png", ImageFormat.SVG: "image/svg+xml"}
_WRITERS = {GainsFormat.NPZ: gains_to_npz, GainsFormat.MAT: gains_to_mat}
_BINARY = {"schema": {"type": "string", "format": "binary"}}

GainsFormatQuery = Annotated[
    GainsFormat,
    Query(
        description="`json` (the document below); `npz` for `numpy.load`; `mat` for MATLAB's `load` and"
        " `scipy.io.loadmat`. Both files hold `W`, `L_<node>`, `M_<source>_<target>`, the error matrix `S`,"
        " `A`, `B`, `C_<node>`, `node_ids` and `edges` (characters other than letters, digits and `_` in a"
        " node id become `_` in variable names).",
    ),
]
GAINS_FILE_RESPONSE: dict[str, Any] = {
    "description": "The gains: JSON, or with `format=npz` / `format=mat` a file download.",
    "content": {media_type: _BINARY for media_type in GAINS_MEDIA_TYPES.values()},
}
IMAGE_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The picture, `width`×`height` pixels (PNG) or an SVG of that size.",
        "content": {"image/png": _BINARY, "image/svg+xml": {"schema": {"type": "string"}}},
    }
}

_low, _high = plots.PIXEL_RANGE
Width = Annotated[int, Query(ge=_low, le=_high, description="Width in pixels.")]
Height = Annotated[int, Query(ge=_low, le=_high, description="Height in pixels.")]
Format = Annotated[ImageFormat, Path(description="`png` or `svg`.")]


def _attachment(design_id: int, extension: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="design-{design_id}.{extension}"'}


def gains_file(design: Design, problem: Problem, gains: Gains, format: GainsFormat) -> Response:
    """The verified gains as a ``.npz`` or ``.mat`` download."""
    try:
        data = _WRITERS[format](problem, gains)
    except ExportError as error:  # node ids that collide as variable names
        raise ApiError(
            422,
            f"Design {design.id} cannot be exported as {format}: {error}; format=json has the gains under"
            " their node ids.",
            title="Cannot export",
            errors=[FieldError("query.format", str(error))],
        ) from None
    return Response(data, media_type=GAINS_MEDIA_TYPES[format], headers=_attachment(design.id, format))


router = APIRouter(prefix="/designs", tags=["plots"], responses=problem_responses(404, 409, 422))


@router.get(
    "/{design_id}/plots/convergence.{format}",
    summary="Algorithm 1's convergence: J_k − 2N·n_x and ‖Q_kP_k − I‖ per iteration, log scale",
    description="From the recorded history of the current attempt, so also while the design runs and for a"
    " design that ended without gains. 409 while no iteration is recorded.",
    response_class=Response,
    responses=IMAGE_RESPONSE,
)
def convergence_plot(
    design_id: int,
    format: Format,
    session: ReadSession,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    design = views.find(session, design_id)
    history = results.history(session, design)
    if not history:
        raise ApiError(
            409,
            f"Design {design.id} is {design.status} and has no recorded iterations to plot"
            + (f": {design.message}" if design.message else "; poll GET /designs/{design.id} until it runs."),
        )
    lower_bound = design.objective_lower_bound
    if lower_bound is None:  # recorded when the run ends; while it runs, Lemma 1's bound 2N·n_x
        problem = designs.stored_problem(design)
        lower_bound = 2.0 * problem.stacked_states
    image = plots.convergence_plot(history, lower_bound, format=format.value, width=width, height=height)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])


@router.get(
    "/{design_id}/plots/errors.{format}",
    summary="Estimation error ‖x(t) − x̂_i(t)‖ of every node over t = 0..steps, log scale (the paper's Fig. 3)",
    description="Simulates the verified gains from x(0) and x̂_i(0) drawn with `seed`, as"
    " `POST /designs/{id}/simulations` with the same `steps` and `seed` does (that route also takes given"
    " initial states and inputs, and returns the numbers). 409 until the design has succeeded as feasible.",
    response_class=Response,
    responses=IMAGE_RESPONSE,
)
def error_plot(
    design_id: int,
    format: Format,
    session: ReadSession,
    settings: SettingsDep,
    steps: Annotated[int, Query(ge=0, description="T: the plot covers t = 0..T.")] = 50,
    seed: Annotated[int, Query(description="Seed for x(0) and x̂_i(0).")] = 0,
    width: Width = plots.DEFAULT_WIDTH,
    height: Height = plots.DEFAULT_HEIGHT,
) -> Response:
    design = views.find(session, design_id)
    problem, gains = views.stored_gains(session, design)
    if steps > settings.max_simulation_steps:
        raise ApiError(
            422,
            f"steps is {steps}; at most {settings.max_simulation_steps} are allowed.",
            title="Invalid request",
            errors=[FieldError("query.steps", f"steps must be at most {settings.max_simulation_steps}")],
        )
    simulation = simulate(problem, gains, steps, seed=seed, max_steps=settings.max_simulation_steps)
    rho = (design.verification or {}).get("spectral_radius")
    title = f"Design {design.id}: estimation error at each node" + (f", ρ(S) = {rho:.4g}" if rho is not None else "")
    image = plots.error_plot(simulation, format=format.value, width=width, height=height, title=title)
    return Response(image, media_type=IMAGE_MEDIA_TYPES[format])
