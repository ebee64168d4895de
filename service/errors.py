"""Every error response is ``application/problem+json`` (RFC 9457).

Routes raise :class:`ApiError`; FastAPI's own errors (422 for a body or query
that does not validate, 404 for an unknown path, 405) and the engine's
:class:`~dse_engine.DseError` (every input error of the engine) are converted here, in one place.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException
from starlette.routing import Match

from dse_engine import DseError, FieldError, ProblemError
from dse_engine.errors import field_path
from service.schemas import FieldProblem, ProblemDetail

logger = logging.getLogger(__name__)

PROBLEM_JSON = "application/problem+json"
MAX_ERRORS_IN_DETAIL = 5


class ApiError(Exception):
    def __init__(
        self,
        status: int,
        detail: str,
        *,
        title: str | None = None,
        errors: Sequence[FieldError] = (),
        headers: dict[str, str] | None = None,
    ):
        super().__init__(detail)
        self.status = status
        self.title = title or HTTPStatus(status).phrase
        self.detail = detail
        self.errors = list(errors)
        self.headers = headers


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI entries for the problem+json responses of a route."""
    return {status: {"model": ProblemDetail, "content": {PROBLEM_JSON: {}}} for status in statuses}


def problem_response(
    request: Request,
    status: int,
    title: str,
    detail: str,
    errors: Sequence[FieldError] = (),
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    body = ProblemDetail(
        title=title,
        status=status,
        detail=detail,
        instance=request.url.path,
        errors=[FieldProblem(field=e.field, message=e.message) for e in errors] or None,
    )
    return JSONResponse(
        body.model_dump(exclude_none=True),
        status_code=status,
        media_type=PROBLEM_JSON,
        headers=headers,
    )


def summary(errors: Sequence[FieldError]) -> str:
    shown = "; ".join(str(error) for error in errors[:MAX_ERRORS_IN_DETAIL])
    more = len(errors) - MAX_ERRORS_IN_DETAIL
    return shown + (f"; and {more} more (see errors)" if more > 0 else "")


def _location(loc: Sequence[str | int]) -> str:
    """``("body", "nodes", 3, "C")`` → ``nodes[3].C``; ``("query", "limit")`` → ``query.limit``."""
    where, rest = (str(loc[0]), tuple(loc[1:])) if loc else ("body", ())
    if where == "body":
        return field_path(rest)
    return f"{where}.{field_path(rest)}" if rest else where


def validation_errors(error: RequestValidationError) -> list[FieldError]:
    result = []
    for item in error.errors():
        field = _location(item.get("loc", ()))
        if item.get("type") == "json_invalid":
            reason = item.get("ctx", {}).get("error", "")
            result.append(FieldError("body", f"body is not valid JSON: {reason}".rstrip(": ")))
        else:
            result.append(FieldError(field, f"{field}: {item.get('msg', 'invalid')}"))
    return result


async def _api_error(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, ApiError)
    return problem_response(request, error.status, error.title, error.detail, error.errors, error.headers)


async def _engine_error(request: Request, error: Exception) -> JSONResponse:
    """Any input error of the engine (the one hierarchy under :class:`~dse_engine.DseError`) is a 422."""
    assert isinstance(error, DseError)
    if isinstance(error, ProblemError):
        title, detail = "Invalid problem document", f"The problem document is invalid: {summary(error.errors)}."
    else:
        title, detail = "Invalid request", f"The request cannot be served: {summary(error.errors)}."
    return problem_response(request, 422, title, detail, error.errors)


async def _validation_error(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, RequestValidationError)
    errors = validation_errors(error)
    return problem_response(request, 422, "Invalid request", f"The request is invalid: {summary(errors)}.", errors)


async def _http_error(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, HTTPException)
    if error.status_code == 400 and isinstance(error.__cause__, UnicodeDecodeError):
        # FastAPI's 400 for a body that is not UTF-8: the same 422 as any other body that is not JSON.
        errors = [FieldError("body", f"body is not valid JSON: it is not UTF-8 ({error.__cause__.reason})")]
        return problem_response(request, 422, "Invalid request", f"The request is invalid: {summary(errors)}.", errors)
    headers = dict(error.headers or {})
    if error.status_code == 405:
        headers["Allow"] = ", ".join(_allowed_methods(request))
    phrase = HTTPStatus(error.status_code).phrase
    detail = str(error.detail) if error.detail and error.detail != phrase else ""
    if not detail and error.status_code == 404:
        detail = f"There is no resource at {request.url.path}; see /docs for the API."
    elif not detail and error.status_code == 405:
        detail = f"{request.method} is not allowed on {request.url.path}; see /docs for the API."
    return problem_response(request, error.status_code, phrase, detail or phrase, headers=headers or None)


def _allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at the request's path (Starlette names only the first route's)."""
    methods: set[str] = set()
    for route in request.app.router.routes:
        match, _ = route.matches(request.scope)
        if match is not Match.NONE:
            methods.update(getattr(route, "methods", None) or ())
    return sorted(methods)


async def _unexpected(request: Request, error: Exception) -> JSONResponse:
    logger.exception("unhandled error on %s %s", request.method, request.url.path, exc_info=error)
    return problem_response(
        request,
        500,
        "Internal Server Error",
        "The server failed on this request; its log has the details. Retrying may not help.",
    )


def install_error_handlers(app: FastAPI) -> None:
    handlers: dict[Any, Any] = {
        ApiError: _api_error,
        DseError: _engine_error,
        RequestValidationError: _validation_error,
        HTTPException: _http_error,
        Exception: _unexpected,
    }
    for kind, handler in handlers.items():
        app.add_exception_handler(kind, handler)
