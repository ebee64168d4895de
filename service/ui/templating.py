"""The dashboard's Jinja2 environment: templates shipped in the package, HTML escaped, two filters."""

from __future__ import annotations

from importlib.resources import files
from typing import Any

from fastapi import Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from service.api.deps import key_caller
from service.ui.auth import COOKIE
from service.ui.views import number

templates = Jinja2Templates(directory=str(files("service.ui") / "templates"))


def _show(value: Any) -> str:
    """A stored value as a table cell: floats to six digits, lists joined, nothing as a dash."""
    if isinstance(value, float):
        return number(value)
    if isinstance(value, list | tuple):
        return "; ".join(str(item) for item in value) or "—"
    return "—" if value is None else str(value)


templates.env.filters["num"] = number
templates.env.filters["show"] = _show


def page(request: Request, name: str, status_code: int = 200, **context: Any) -> HTMLResponse:
    """``name`` rendered for ``request``; every template may use ``root`` (the app's root path) and ``signed_in``
    (a valid key is in the cookie: the page offers to sign out)."""
    keys = request.app.state.settings.api_key_list
    signed_in = bool(keys) and key_caller(keys, request.cookies.get(COOKIE, "")) is not None
    base = {"root": request.scope.get("root_path", ""), "signed_in": signed_in}
    return templates.TemplateResponse(request, name, {**base, **context}, status_code=status_code)


def fragment(request: Request, name: str, **context: Any) -> str:
    """``name`` rendered as text, for an event of the live stream."""
    base = {"root": request.scope.get("root_path", ""), "request": request}
    return templates.get_template(name).render({**base, **context})
