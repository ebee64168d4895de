"""Exceptions raised by the engine.

Domain errors subclass built-ins so that callers can catch them generically
(a malformed problem is a ``ValueError``), while the service maps each class to
one HTTP status in a single handler.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class FieldError:
    """One violation, located by a path into the problem document.

    ``field`` uses the document's own spelling, e.g. ``nodes[3].C`` or
    ``edges[2].target``; ``message`` says what is wrong in words a person can act on.
    """

    field: str
    message: str

    def __str__(self) -> str:
        return self.message if self.message.startswith(self.field) else f"{self.field}: {self.message}"


class DseError(ValueError):
    """Base of every input error the engine raises: :attr:`errors` lists each violation.

    A ``ValueError`` so that callers can catch it generically; the service maps
    each subclass to one HTTP status.
    """

    def __init__(self, errors: list[FieldError] | str):
        if isinstance(errors, str):
            errors = [FieldError("", errors)]
        self.errors = list(errors)
        super().__init__("; ".join(str(e) for e in self.errors))


class ProblemError(DseError):
    """The problem document (or the arrays or request given in its place) is not valid.

    All violations found are collected in :attr:`errors`, not only the first.
    """


class GainsError(DseError):
    """A gains document does not fit the problem it is said to solve; every mismatch is listed."""


class ExportError(DseError):
    """The gains cannot be written in the requested file format (e.g. node ids that collide as names)."""


class PlotError(DseError):
    """What was asked to be drawn cannot be (an empty history, a size out of range)."""


# The tags of a link_loss's forms (dse_engine.model.options.LinkLossSpec): left out of a field's path, which names
# link_loss's fields as its own errors do: link_loss.p_fail, link_loss['1->2'].p_fail.
_LOSS_FORMS = ("probability", "gilbert_elliott", "per_edge")


def field_path(location: Sequence[str | int]) -> str:
    """Render a pydantic error location as ``nodes[3].C[0][1]`` (``options.link_loss['1->2'].p_fail``)."""
    path, in_loss, edge_key = "", False, False
    for part in location:
        if in_loss and part in _LOSS_FORMS:
            edge_key = part == "per_edge"
            continue
        if isinstance(part, int):
            path += f"[{part}]"
        elif edge_key:
            path += f"['{part}']"
        else:
            path += f".{part}" if path else str(part)
        in_loss, edge_key = part == "link_loss" or (edge_key and not isinstance(part, int)), False
    return path or "body"
