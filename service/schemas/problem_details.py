"""The body of every error response: an RFC 9457 problem document."""

from __future__ import annotations

from pydantic import BaseModel, Field


class FieldProblem(BaseModel):
    field: str = Field(description="Path into the request, e.g. `nodes[3].C` or `query.limit`.")
    message: str


class ProblemDetail(BaseModel):
    """An RFC 9457 problem document; every 4xx and 5xx response is one."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    instance: str | None = Field(None, description="The request path.")
    errors: list[FieldProblem] | None = Field(None, description="Each invalid field, when any.")
