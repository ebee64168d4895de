"""Which methods a path supports (for the ``Allow`` header of a 405), and HEAD answered as GET.

FastAPI routes list only the methods they are declared with, so a GET route refuses HEAD;
HTTP (RFC 9110 §9.3.2) wants HEAD wherever GET is served, with GET's headers and no body.
"""

from __future__ import annotations

from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")


def allowed_methods(scope: Scope) -> list[str]:
    """Every method that some route of the app serves at the scope's path; HEAD wherever GET is."""
    routes = scope["app"].router.routes
    allowed = [
        method
        for method in METHODS
        if any(route.matches({**scope, "method": method})[0] is Match.FULL for route in routes)
    ]
    return [*allowed, "HEAD"] if "GET" in allowed else allowed


class HeadAsGet:
    """Answers HEAD on a path served by GET as that GET would be answered, without the body."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return
        if "GET" not in allowed_methods(scope):
            await self.app(scope, receive, send)  # the app's 405 names the allowed methods
            return

        async def without_body(message: Message) -> None:
            if message["type"] == "http.response.body":
                message = {**message, "body": b""}
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, without_body)
