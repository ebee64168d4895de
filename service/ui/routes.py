"""The dashboard at /ui: its routers, its static files, the sign-in and sign-out forms, and what a request
without a key or from another site gets. :func:`install` mounts it on the app."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, FastAPI, Form, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response

from service.api.deps import SettingsDep, key_caller
from service.errors import ApiError
from service.ui import actions, compare, live, pages, study_pages, submit
from service.ui.auth import COOKIE, COOKIE_PATH, ForeignOrigin, KeyRequired, SameOrigin
from service.ui.templating import page

STATIC = Path(str(files("service.ui") / "static"))
MEDIA_TYPES = {".js": "text/javascript", ".css": "text/css"}

router = APIRouter(prefix="/ui", include_in_schema=False)
for module in (pages, live, actions, compare, study_pages, submit):
    router.include_router(module.router)


@router.get("")
def home(request: Request) -> RedirectResponse:
    return RedirectResponse(request.url_for("designs_list"))


@router.get("/static/{name}")
def static(name: str) -> FileResponse:
    # Only the scripts and the style sheet shipped in the package, by plain name: no path from the request is opened.
    shipped = {path.name: path for path in STATIC.iterdir() if path.suffix in MEDIA_TYPES}
    if name not in shipped:
        raise ApiError(404, f"The dashboard ships no file {name}.")
    return FileResponse(
        shipped[name],
        media_type=MEDIA_TYPES[shipped[name].suffix],
        headers={"Cache-Control": "public, max-age=86400"},  # versioned names (htmx-2.0.11.min.js)
    )


def _local(target: str) -> str:
    """Where to go after signing in: a dashboard path only, never another site."""
    return target if target.startswith("/ui") and not target.startswith("//") else "/ui/designs"


@router.post("/sign-in", dependencies=[SameOrigin])
def sign_in(request: Request, settings: SettingsDep, key: str = Form(""), next: str = Form("/ui/designs")) -> Response:
    if settings.api_key_list and key_caller(settings.api_key_list, key) is None:
        return page(request, "sign_in.html", status_code=401, wrong=True, next=_local(next))
    response = RedirectResponse(_local(next), status_code=303)
    response.set_cookie(
        COOKIE, key, path=COOKIE_PATH, httponly=True, samesite="strict", secure=request.url.scheme == "https"
    )
    return response


@router.post("/sign-out", dependencies=[SameOrigin])
def sign_out() -> Response:
    response = RedirectResponse("/ui/designs", status_code=303)
    response.delete_cookie(COOKIE, path=COOKIE_PATH, httponly=True, samesite="strict")
    return response


def install(app: FastAPI) -> None:
    """Serve the dashboard at /ui on ``app``."""
    app.include_router(router)

    @app.exception_handler(KeyRequired)
    async def _sign_in_first(request: Request, _: Exception) -> HTMLResponse:
        target = request.url.path if request.method == "GET" else "/ui/designs"
        return page(request, "sign_in.html", status_code=401, wrong=False, next=target)

    api_error = app.exception_handlers[ApiError]

    @app.exception_handler(ApiError)
    async def _as_page(request: Request, error: Exception) -> Response:
        """On a dashboard page the API's answer (a 404 for a design the caller may not see) as a page."""
        if not request.url.path.startswith("/ui/") or not isinstance(error, ApiError):
            return await api_error(request, error)
        return page(request, "error.html", status_code=error.status, error=error)

    @app.exception_handler(ForeignOrigin)
    async def _foreign(request: Request, _: Exception) -> Response:
        detail = "A dashboard form must be sent from a page of this server (its Origin or Referer names another)."
        return HTMLResponse(detail, status_code=403)
