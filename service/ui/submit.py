"""The submit page: a problem document pasted, uploaded, or started from an example, one field per part of it.

The document is checked exactly as ``POST /designs`` checks it (the API's own route function does the work); each
error of the problem+json ``errors`` is shown next to the part of the document its path names (``nodes[1].C``
beside *nodes*). What was typed is shown again with the errors: nothing submitted is lost."""

from __future__ import annotations

import json
from typing import Any

from fastapi import APIRouter, Request, Response, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse
from pydantic import ValidationError

from dse_engine import FieldError, ProblemDocument, ProblemError, paper_document
from dse_engine.examples import PAPER_CASES
from dse_engine.model.document import errors_from_validation
from service.api.deps import SettingsDep
from service.api.routes.designs import submit_design
from service.errors import ApiError
from service.ui.auth import SameOrigin, UiDesigns
from service.ui.templating import page

router = APIRouter(prefix="/submit")
PARTS = tuple(ProblemDocument.model_fields)  # system, nodes, edges, graph, adjacency, options
WHOLE = "document"  # the field of a whole document, pasted or uploaded
LINE = 72


def _part_of(field: str) -> str:
    """The form field an error's path belongs to: its first name if that is a part of the document."""
    first = field.split("[", 1)[0].split(".", 1)[0]
    return first if first in PARTS else WHOLE


def _pretty(value: Any, depth: int = 0) -> str:
    """JSON to edit: what fits in :data:`LINE` characters on one line (a matrix row, a node), the rest an item a
    line."""
    pad, inner = " " * depth, " " * (depth + 1)
    if len(flat := json.dumps(value)) <= LINE:
        return flat
    if isinstance(value, dict):
        items = [f"{inner}{json.dumps(key)}: {_pretty(item, depth + 1)}" for key, item in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(value, list):
        return "[\n" + ",\n".join(inner + _pretty(item, depth + 1) for item in value) + f"\n{pad}]"
    return flat


def _as_parts(document: Any) -> dict[str, str]:
    if not isinstance(document, dict):
        return {}
    return {part: _pretty(document[part]) for part in PARTS if document.get(part) is not None}


def _form(
    request: Request,
    parts: dict[str, str],
    errors: list[FieldError],
    status_code: int = 200,
    *,
    pasted: str = "",
    example: str = "gb",
) -> HTMLResponse:
    by_field: dict[str, list[str]] = {}
    for error in errors:
        by_field.setdefault(_part_of(error.field), []).append(error.message)
    return page(
        request,
        "submit.html",
        status_code=status_code,
        parts=PARTS,
        values=parts,
        errors=by_field,
        examples=list(PAPER_CASES),
        example=example,
        pasted=pasted,
    )


@router.get("", response_class=HTMLResponse)
def submit_form(request: Request, designs: UiDesigns, example: str | None = None) -> HTMLResponse:
    del designs  # asked for its caller only: without a key the sign-in page answers
    if example is None:
        return _form(request, {}, [])
    if example not in PAPER_CASES:
        return _form(request, {}, [FieldError(WHOLE, f"There is no example {example!r}.")], 404)
    return _form(request, _as_parts(paper_document(example)), [], example=example)


def _read(parts: dict[str, str], whole: str) -> tuple[Any, list[FieldError]]:
    """The document from the whole text if one was given, else from its parts; JSON errors by field."""
    if whole.strip():
        try:
            return json.loads(whole), []
        except json.JSONDecodeError as error:
            return None, [FieldError(WHOLE, f"The document is not JSON: {error}.")]
    document, errors = {}, []
    for part, text in parts.items():
        if not text.strip():
            continue
        try:
            document[part] = json.loads(text)
        except json.JSONDecodeError as error:
            errors.append(FieldError(part, f"{part} is not JSON: {error}."))
    return document, errors


@router.post("", dependencies=[SameOrigin], response_class=HTMLResponse)
async def submit(request: Request, designs: UiDesigns, settings: SettingsDep) -> Response:
    form = await request.form()
    parts = {part: str(form.get(part) or "") for part in PARTS}
    whole = str(form.get("pasted") or "")
    upload = form.get("upload")
    if isinstance(upload, UploadFile) and upload.filename:
        whole = (await upload.read()).decode("utf-8", errors="replace")
    data, errors = _read(parts, whole)
    if errors:  # a whole document that is not JSON is shown again as it was
        return _form(request, parts, errors, 422, pasted=whole if data is None else "")
    try:
        document = ProblemDocument.model_validate(data)
        created = submit_design(document, Response(), designs, settings)
    except ValidationError as error:
        errors = errors_from_validation(error, ProblemDocument)
    except ProblemError as error:
        errors = list(error.errors)
    except ApiError as error:
        errors = list(error.errors) or [FieldError(WHOLE, error.detail)]
    if errors:
        return _form(request, _as_parts(data) or parts, errors, 422)
    return RedirectResponse(request.url_for("design_page", design_id=created.id), status_code=303)
