"""Every error response is ``application/problem+json`` (RFC 9457).

Routes raise :class:`ApiError`; FastAPI's own errors (422 for a body or query
that does not validate, 404 for an unknown path, 405) and the engine's
:class:`~dse_engine.DseError` (every input error of the engine) are converted here, in one place.
"""

from __future__ import annotations

import difflib
import logging
import math
import re
import types
import typing
from collections.abc import Sequence
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel
from starlette.exceptions import HTTPException

from dse_engine import DseError, FieldError, ProblemError
from dse_engine.errors import field_path
from service.schemas.problem_details import FieldProblem, ProblemDetail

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


def validation_errors(error: RequestValidationError, request: Request | None = None) -> list[FieldError]:
    result = []
    for item in error.errors():
        field = _location(item.get("loc", ()))
        message = item.get("msg", "invalid")
        if item.get("type") == "json_invalid":
            result.append(FieldError("body", _not_json(error.body, item)))
        elif field == "body" and request is not None and (plainly := _unread_body(request, error.body)):
            result.append(plainly)
        else:
            message = _plainly(item, request) or message
            result.append(FieldError(field, message if message.startswith(field) else f"{field}: {message}"))
    return result


BOUNDS = {"greater_than", "greater_than_equal", "less_than", "less_than_equal", "finite_number"}


def _plainly(item: dict[str, Any], request: Request | None) -> str | None:
    """What pydantic says in its own terms, said of this API's inputs: a bound broken by NaN is a number that is
    not finite, a text too long is counted in characters, an unknown key gets the closest allowed one."""
    kind, given, context = item.get("type"), item.get("input"), item.get("ctx") or {}
    if kind in BOUNDS and not isinstance(given, bool):
        try:
            finite = math.isfinite(float(given))
        except (TypeError, ValueError):
            finite = True
        if not finite:
            return f"must be a finite number, not {given!r}"
    if kind == "too_long" and isinstance(given, str):  # a length checked after validation: pydantic says "items"
        most = context.get("max_length") or re.search(r"at most (\d+)", item.get("msg", ""))
        if most is not None:
            return f"should have at most {most if isinstance(most, int) else most[1]} characters, not {len(given)}"
    if kind == "extra_forbidden" and request is not None:
        loc = tuple(item.get("loc", ()))
        allowed = _allowed_keys(request, loc)
        close = difflib.get_close_matches(str(loc[-1]), allowed, n=1) if loc else []
        known = f"; the allowed keys are {', '.join(repr(key) for key in allowed)}" if allowed else ""
        return f"is not a known key; did you mean {close[0]!r}?" if close else f"is not a known key{known}"
    return None


def _allowed_keys(request: Request, loc: Sequence[str | int]) -> list[str]:
    """The keys the body model of the request's route allows at ``loc`` (a pydantic location, ending in the
    unknown key); [] where the model cannot be followed there."""
    body = getattr(request.scope.get("route"), "body_field", None)
    model: Any = body.field_info.annotation if body is not None else None
    for part in loc[1:-1]:
        model = _within(model, part)
    model = _within(model, None)
    if not (isinstance(model, type) and issubclass(model, BaseModel)):
        return []
    return [field.alias or name for name, field in model.model_fields.items()]


def _within(annotation: Any, part: str | int | None) -> Any:
    """The type at ``part`` (a field name, a list index, a union member's name) of ``annotation``; ``None`` to
    unwrap only Optional and Annotated."""
    origin, arguments = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return _within(arguments[0], part)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in arguments if a is not type(None)]
        named = [a for a in members if getattr(a, "__name__", None) == part]
        if named:
            return named[0]
        models = [a for a in members if isinstance(a, type) and issubclass(a, BaseModel)]
        return _within(models[0] if len(models) == 1 else (members[0] if len(members) == 1 else None), part)
    if part is None:
        return annotation
    if isinstance(part, int):
        return arguments[0] if origin in (list, tuple, Sequence) and arguments else None
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        for name, field in annotation.model_fields.items():
            if part in (name, field.alias):
                return field.annotation
    return None


def _not_json(text: Any, item: dict[str, Any]) -> str:
    """Where the JSON breaks, as line and column (1-based), like json.JSONDecodeError counts them."""
    reason = item.get("ctx", {}).get("error", "")
    position = item["loc"][-1] if isinstance(item["loc"][-1], int) else None
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if not isinstance(text, str) or position is None:
        return f"the body is not valid JSON: {reason}".rstrip(": ")
    line = text.count("\n", 0, position) + 1
    column = position - text.rfind("\n", 0, position)
    return f"the body is not valid JSON: line {line}, column {column}: {reason}".rstrip(": ")


def _unread_body(request: Request, body: Any) -> FieldError | None:
    """Why a body route got no JSON at all: no body, or a Content-Type that is not JSON
    (FastAPI then passes the bytes on unparsed, and the error would say only "not an object")."""
    send = "send the body as JSON with the header `Content-Type: application/json`"
    if body is None and request.headers.get("content-length", "0") != "0":
        return FieldError("body", "the body is JSON null; it must be a JSON object")
    if body is None or body == b"":
        return FieldError("body", f"the request has no body; {send}")
    if not isinstance(body, bytes):
        return None
    given = request.headers.get("content-type")
    if not given:
        return FieldError("header.content-type", f"the request has no Content-Type header; {send}")
    return FieldError("header.content-type", f"Content-Type is '{given}', not JSON; {send}")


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
    errors = validation_errors(error, request)
    if any(e.field == "header.content-type" for e in errors):  # a body that is not JSON: the media type is refused
        return problem_response(
            request, 415, "Unsupported Media Type", f"The request is invalid: {summary(errors)}.", errors
        )
    return problem_response(request, 422, "Invalid request", f"The request is invalid: {summary(errors)}.", errors)


async def _http_error(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, HTTPException)
    if error.status_code == 400 and isinstance(error.__cause__, UnicodeDecodeError):
        # FastAPI's 400 for a body that is not UTF-8: the same 422 as any other body that is not JSON.
        errors = [FieldError("body", f"body is not valid JSON: it is not UTF-8 ({error.__cause__.reason})")]
        return problem_response(request, 422, "Invalid request", f"The request is invalid: {summary(errors)}.", errors)
    headers = dict(error.headers or {})  # a 405's Allow header is completed by service.api.methods
    phrase = HTTPStatus(error.status_code).phrase
    detail = str(error.detail) if error.detail and error.detail != phrase else ""
    if not detail and error.status_code == 404:
        detail = f"There is no resource at {request.url.path}; see /docs for the API."
    elif not detail and error.status_code == 405:
        detail = f"{request.method} is not allowed on {request.url.path}; see /docs for the API."
    return problem_response(request, error.status_code, phrase, detail or phrase, headers=headers or None)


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
