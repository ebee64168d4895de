"""Which methods a path supports (the ``Allow`` header of a 405), and HEAD answered as GET.

FastAPI routes list only the methods they are declared with, so a GET route refuses HEAD
and a 405 names the methods of one route, not of every route at its path; HTTP (RFC 9110
§9.3.2, §15.5.6) wants HEAD wherever GET is served, with GET's headers and no body, and
a 405's ``Allow`` to list every method the path serves.
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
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
    """Answers HEAD on a path served by GET as that GET would be answered, without the body,
    and gives every 405 the ``Allow`` header of its path."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        head = scope["method"] == "HEAD" and "GET" in allowed_methods(scope)  # otherwise the app's 405 answers it

        async def answer(message: Message) -> None:
            if message["type"] == "http.response.start" and message["status"] == 405:
                MutableHeaders(scope=message)["Allow"] = ", ".join(allowed_methods(scope))
            if head and message["type"] == "http.response.body":
                message = {**message, "body": b""}
            await send(message)

        await self.app({**scope, "method": "GET"} if head else scope, receive, answer)
