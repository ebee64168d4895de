"""Exceptions raised by the engine.

Domain errors subclass built-ins so that callers can catch them generically
(a malformed problem is a ``ValueError``), while the service maps each class to
one HTTP status in a single handler.
"""

from __future__ import annotations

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


class ProblemError(ValueError):
    """The problem document (or the arrays given in its place) is not valid.

    All violations found are collected in :attr:`errors`, not only the first.
    """

    def __init__(self, errors: list[FieldError]):
        self.errors = list(errors)
        super().__init__("; ".join(str(e) for e in self.errors))


class GainsError(ValueError):
    """A gains document does not fit the problem it is said to solve."""
