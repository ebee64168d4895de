"""What a design's page does and fetches: cancel, simulate, the downloads and the pictures.

Each calls the API's own route function with the store of the dashboard's caller, so the answers (and the 404 of a
design the caller may not see) are exactly the API's."""

from __future__ import annotations

import json
from enum import StrEnum

from fastapi import APIRouter, Form, Request, Response
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from pydantic import ValidationError

from dse_engine import FieldError
from dse_engine.model.document import errors_from_validation
from service.api.deps import SettingsDep
from service.api.files import GainsFormat, ImageFormat
from service.api.routes import comparisons
from service.api.routes import designs as api
from service.errors import ApiError
from service.schemas.designs import SimulationRequest, StochasticSimulation
from service.ui import charts
from service.ui.auth import SameOrigin, UiDesigns
from service.ui.templating import page

router = APIRouter(prefix="/designs")


@router.post("/{design_id}/cancel", dependencies=[SameOrigin])
def cancel(request: Request, design_id: int, designs: UiDesigns, settings: SettingsDep) -> RedirectResponse:
    """Cancel, then back to the design's page (a 409 there: it has already ended, which the page shows)."""
    api.cancel_design(design_id, Response(), designs, settings)
    return RedirectResponse(request.url_for("design_page", design_id=design_id), status_code=303)


@router.post("/{design_id}/simulations", dependencies=[SameOrigin], response_class=HTMLResponse)
def simulate(
    request: Request,
    design_id: int,
    designs: UiDesigns,
    settings: SettingsDep,
    steps: str = Form(""),
    runs: str = Form("1"),
    seed: str = Form("0"),
    link_loss: str = Form(""),
    noise: str = Form(""),
) -> HTMLResponse:
    """The simulation form's answer: the error chart, or the errors (each naming its field) in its place."""
    given: dict[str, object] = {"steps": steps, "runs": runs, "seed": seed}
    given.update({"link_loss": link_loss} if link_loss else {})
    try:
        given.update({"noise": json.loads(noise)} if noise.strip() else {})
    except json.JSONDecodeError as error:
        return page(request, "_simulation.html", errors=[FieldError("noise", f"noise is not JSON: {error}")])
    try:
        body = SimulationRequest.model_validate(given)
        answer = api.simulate_design(design_id, body, designs, settings)
    except ValidationError as error:
        return page(request, "_simulation.html", errors=errors_from_validation(error, SimulationRequest))
    except ApiError as error:
        return page(request, "_simulation.html", errors=error.errors, detail=error.detail)
    stochastic = isinstance(answer, StochasticSimulation)
    per_node = answer.rmse if stochastic else answer.error_norms
    title = f"{'RMSE over runs' if stochastic else 'Error ‖x − x̂ᵢ‖'} per node, log scale"
    chart = charts.line_chart(title, [charts.Series(node, v) for node, v in per_node.items()], x_label="t", log=True)
    note = getattr(answer, "trust_note", None) or answer.precision_note
    return page(request, "_simulation.html", chart=chart, note=note, errors=[])


class Download(StrEnum):
    PROBLEM = "problem.json"
    RESULT = "result.json"
    GAINS = "gains.json"
    GAINS_NPZ = "gains.npz"
    GAINS_MAT = "gains.mat"


@router.get("/{design_id}/download/{name}")
def download(design_id: int, name: Download, designs: UiDesigns) -> Response:
    attachment = {"Content-Disposition": f'attachment; filename="design-{design_id}-{name.value}"'}
    if name is Download.PROBLEM:
        document = api.get_problem(design_id, designs).model_dump(mode="json")
    elif name is Download.RESULT:
        answer = api.get_result(design_id, designs)
        answer.headers.update(attachment)
        return answer
    else:
        format = {Download.GAINS: GainsFormat.JSON, Download.GAINS_NPZ: GainsFormat.NPZ}.get(name, GainsFormat.MAT)
        gains = api.get_gains(design_id, designs, format)
        if isinstance(gains, Response):
            gains.headers.update(attachment)
            return gains
        document = gains.model_dump(mode="json")
    return JSONResponse(document, headers=attachment)


class Picture(StrEnum):
    ERRORS = "errors"
    COMPARISON = "comparison"


@router.get("/{design_id}/plots/{name}.png")
def picture(design_id: int, name: Picture, designs: UiDesigns, settings: SettingsDep) -> Response:
    """The API's pictures; the convergence chart is drawn by the page itself (service.ui.charts)."""
    if name is Picture.ERRORS:
        return api.error_plot(design_id, ImageFormat.PNG, designs, settings)
    options = comparisons.comparison_query()
    return comparisons.comparison_plot(design_id, ImageFormat.PNG, designs, settings, options)
