"""Who a dashboard request is for, by the API's own rule, and the stores bound to them.

Without API keys every visitor is a caller by host, as with the API. With keys, the key is entered once on the
sign-in page and kept in a cookie that scripts cannot read (HttpOnly), that no other site's page sends
(SameSite=Strict) and that only /ui receives; it is never put in a URL. A request without a valid key gets the
sign-in page and nothing else. Every form that changes something (sign in, submit, cancel, simulate) must come
from a page of this server: its Origin (or Referer) must name this host, so another site cannot post it.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends, Request

from service.api.deps import DatabaseDep, SettingsDep, host_caller, key_caller
from service.store.base import Caller
from service.store.repository import DesignStore
from service.store.studies import StudyStore

COOKIE = "dse_key"
COOKIE_PATH = "/ui"


class KeyRequired(Exception):
    """The service has API keys and the request carries none of them: the sign-in page answers (401)."""


class ForeignOrigin(Exception):
    """A form posted from a page that is not this server's: refused (403)."""


def ui_caller(request: Request, settings: SettingsDep) -> Caller:
    keys = settings.api_key_list
    if not keys:
        return host_caller(request)
    caller = key_caller(keys, request.cookies.get(COOKIE, ""))
    if caller is None:
        raise KeyRequired
    return caller


UiCallerDep = Annotated[Caller, Depends(ui_caller)]


def same_origin(request: Request) -> None:
    """Refuse a state-changing request whose Origin (or, without one, Referer) is not this server."""
    source = request.headers.get("origin") or request.headers.get("referer")
    if not source or urlsplit(source).netloc != request.headers.get("host"):
        raise ForeignOrigin


SameOrigin = Depends(same_origin)


def ui_designs(database: DatabaseDep, caller: UiCallerDep) -> DesignStore:
    return DesignStore(database, caller)


def ui_studies(database: DatabaseDep, caller: UiCallerDep) -> StudyStore:
    return StudyStore(database, caller)


UiDesigns = Annotated[DesignStore, Depends(ui_designs)]
UiStudies = Annotated[StudyStore, Depends(ui_studies)]
