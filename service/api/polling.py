"""What a poller gets besides the body: an ``ETag`` and 304 for an unchanged ``If-None-Match``,
``Retry-After`` while a design or study is unfinished, and ``Link`` headers on the list pages."""

from __future__ import annotations

import hashlib
from typing import Annotated, Any

from fastapi import Header, Request, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel

IfNoneMatch = Annotated[
    str | None,
    Header(description="An ETag of an earlier answer: 304 without a body while it is still the current one."),
]

NOT_MODIFIED: dict[int | str, dict[str, Any]] = {
    304: {"description": "Not Modified: the ETag in `If-None-Match` is still the current one; no body."}
}
ETAG_HEADER = {"ETag": {"description": "A strong validator of the body.", "schema": {"type": "string"}}}
RETRY_AFTER_HEADER = {
    "Retry-After": {
        "description": "Seconds until the next poll is worth making; only while unfinished.",
        "schema": {"type": "integer"},
    }
}
LINK_HEADER = {
    "Link": {
        "description": 'The next and previous pages (RFC 8288: `</designs?offset=20>; rel="next"`).',
        "schema": {"type": "string"},
    }
}


def retry_after(finished: bool, seconds: int) -> dict[str, str]:
    """The Retry-After header of an answer about something unfinished; none once it has ended."""
    return {} if finished else {"Retry-After": str(seconds)}


def _matches(if_none_match: str | None, etag: str) -> bool:
    """RFC 9110's weak comparison, which If-None-Match uses: ``W/`` is ignored; ``*`` matches any."""
    if not if_none_match:
        return False
    tags = [tag.strip() for tag in if_none_match.split(",")]
    return "*" in tags or any(tag.removeprefix("W/") == etag for tag in tags)


def conditional(model: BaseModel, if_none_match: str | None, headers: dict[str, str] | None = None) -> Response:
    """``model`` as JSON with an ETag (the SHA-256 of the body), or a 304 when ``If-None-Match`` has it."""
    response = JSONResponse(model.model_dump(mode="json"), headers=headers)
    etag = f'"{hashlib.sha256(bytes(response.body)).hexdigest()[:32]}"'
    if _matches(if_none_match, etag):
        return Response(status_code=304, headers={**(headers or {}), "ETag": etag})
    response.headers["ETag"] = etag
    return response


def page_links(request: Request, limit: int, offset: int, total: int) -> dict[str, str]:
    """A ``Link`` header naming the next and previous pages (the request's other parameters kept)."""
    pages = []
    if offset + limit < total:
        pages.append((offset + limit, "next"))
    if offset > 0:
        pages.append((max(0, offset - limit), "prev"))
    links = []
    for page_offset, relation in pages:
        url = request.url.include_query_params(limit=limit, offset=page_offset)
        links.append(f'<{url.path}?{url.query}>; rel="{relation}"')
    return {"Link": ", ".join(links)} if links else {}
