"""The interactive API docs (/docs, Swagger UI; /redoc), served with the assets that the
``fastapi-offline`` package ships, so that they work on a machine without internet access;
and what the OpenAPI document says beyond what the routes declare (:func:`document_links`)."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import FileResponse, HTMLResponse

from service.errors import ApiError

ASSETS = Path(str(files("fastapi_offline") / "static"))
ASSET_PREFIX = "/docs/assets"
OAUTH2_REDIRECT = "/docs/oauth2-redirect"

router = APIRouter(include_in_schema=False)


def _asset(request: Request, name: str) -> str:
    return f"{request.scope.get('root_path', '')}{ASSET_PREFIX}/{name}"


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    root = request.scope.get("root_path", "")
    return get_swagger_ui_html(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - Swagger UI",
        swagger_js_url=_asset(request, "swagger-ui-bundle.js"),
        swagger_css_url=_asset(request, "swagger-ui.css"),
        swagger_favicon_url=_asset(request, "favicon.png"),
        oauth2_redirect_url=f"{root}{OAUTH2_REDIRECT}",
        # Swagger UI would fetch a validity badge from validator.swagger.io otherwise.
        swagger_ui_parameters={**(request.app.swagger_ui_parameters or {}), "validatorUrl": None},
    )


@router.get(OAUTH2_REDIRECT)
def swagger_ui_redirect() -> HTMLResponse:
    return get_swagger_ui_oauth2_redirect_html()


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    return get_redoc_html(
        openapi_url=f"{request.scope.get('root_path', '')}{request.app.openapi_url}",
        title=f"{request.app.title} - ReDoc",
        redoc_js_url=_asset(request, "redoc.standalone.js"),
        redoc_favicon_url=_asset(request, "favicon.png"),
        with_google_fonts=False,
    )


@router.get(ASSET_PREFIX + "/{name}")
def asset(name: str) -> FileResponse:
    # Only the files shipped in the package's folder, by plain name: no path from the request is opened.
    shipped = {path.name: path for path in ASSETS.iterdir() if path.is_file()}
    if name not in shipped:
        raise ApiError(404, f"There is no docs asset {name}; /docs loads the ones it needs.")
    return FileResponse(shipped[name])


def document_links(app: FastAPI) -> None:
    """OpenAPI links from the 202 of ``POST /designs`` and ``POST /studies`` to every operation that
    takes the new id (its path's ``{design_id}`` or ``{study_id}``), so that a stateful tester or
    a client generator can chain them; derived from the document itself, so none is missed."""
    build = app.openapi
    origins = {"/designs": "design_id", "/studies": "study_id"}

    def openapi() -> dict[str, Any]:
        schema = build()
        paths = schema["paths"]
        for origin, parameter in origins.items():
            accepted = paths[origin]["post"]["responses"]["202"]
            if "links" in accepted:
                continue  # built before: the document is cached
            accepted["links"] = {
                operation["operationId"]: {
                    "operationId": operation["operationId"],
                    "parameters": {parameter: "$response.body#/id"},
                    "description": operation.get("summary", ""),
                }
                for path, operations in paths.items()
                if path.startswith(f"{origin}/{{{parameter}}}")
                for operation in operations.values()
            }
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


# What the problem document's checks require beyond its pydantic types, in JSON Schema where it can be said (the
# rest is in the descriptions): so that generated clients and property-based testers send what is accepted.
# (schema, property): keywords for the property's array (a nullable one's array variant), and for its rows.
PROBLEM_CONSTRAINTS: dict[tuple[str, str], tuple[dict[str, Any], dict[str, Any]]] = {
    ("SystemSpec", "A"): ({"minItems": 1}, {"minItems": 1}),
    ("SystemSpec", "B"): ({"minItems": 1}, {}),  # a row may be empty: B = [[]] is a plant without input
    ("NodeSpec", "C"): ({}, {"minItems": 1}),
    ("ProblemDocument", "nodes"): ({"minItems": 1}, {}),
    ("ProblemDocument", "adjacency"): ({"minItems": 1}, {"minItems": 1, "items": {"type": "integer", "enum": [0, 1]}}),
}
PROBLEM_RULES = {
    ("SystemSpec", "A"): "A is square, n×n with n ≥ 1; every entry a finite number.",
    ("SystemSpec", "B"): "B has n rows of equal length m ≥ 1.",
    ("NodeSpec", "C"): "Each row has n entries (the number of states).",
    ("ProblemDocument", "nodes"): "Node ids are unique (compared as text).",
    ("ProblemDocument", "edges"): "Each edge names two different nodes of nodes; no edge twice.",
    ("ProblemDocument", "adjacency"): "N×N for the N nodes, entries 0 or 1, zero diagonal.",
}


def document_constraints(app: FastAPI) -> None:
    """Add :data:`PROBLEM_CONSTRAINTS` and :data:`PROBLEM_RULES` to the OpenAPI components of the problem document."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        schema = build()
        components = schema.get("components", {}).get("schemas", {})
        for (name, field), rule in PROBLEM_RULES.items():
            prop = components.get(name, {}).get("properties", {}).get(field)
            if prop is None or rule in prop.get("description", ""):
                continue  # not in this document, or added before: the document is cached
            prop["description"] = f"{prop.get('description', '')} {rule}".strip()
            outer, rows = PROBLEM_CONSTRAINTS.get((name, field), ({}, {}))
            for array in [prop, *prop.get("anyOf", [])]:
                if array.get("type") == "array":
                    array.update(outer)
                    if rows and array.get("items", {}).get("type") == "array":
                        array["items"].update(rows)
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
