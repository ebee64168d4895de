"""A limit on the size of request bodies, enforced before a route reads them."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import PROBLEM_JSON


def _too_large(limit: int) -> HTTPException:
    return HTTPException(413, f"The request body is larger than {limit} bytes (DSE_MAX_BODY_BYTES).")


class BodySizeLimit:
    """413 for a body over ``max_bytes``: at once when ``Content-Length`` says so,
    otherwise as soon as the bytes received pass the limit (a chunked upload).

    The 413 is raised as an :class:`HTTPException` from inside the route's body read,
    so the app's error handlers render it as problem+json like every other error.
    """

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            # Drop the body unread: the route would only read it to refuse it.
            async def refuse() -> Message:
                raise _too_large(self.max_bytes)

            await self.app(scope, refuse, send)
            return
        received = 0

        async def counting() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    raise _too_large(self.max_bytes)
            return message

        await self.app(scope, counting, send)


def document_body_limit(app: FastAPI) -> None:
    """List 413 in the OpenAPI document of every operation with a request body: those are the
    routes that read a body, so the ones where :class:`BodySizeLimit` refuses one."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = build()
            too_large = {
                "description": "The request body is larger than DSE_MAX_BODY_BYTES.",
                "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/ProblemDetail"}}},
            }
            for operations in schema["paths"].values():
                for operation in operations.values():
                    if "requestBody" in operation:
                        operation["responses"].setdefault("413", too_large)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
