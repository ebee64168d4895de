"""A design's status and the state machine it moves through, declared once.

Stdlib only: the server stores these values, and the client and the command line
(which must start without the numerics) read them from the API's answers.
"""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"  # Algorithm 1 ran to an outcome, with or without gains
    FAILED = "failed"  # the run raised, or its worker died too many times
    CANCELLED = "cancelled"

    def is_final(self) -> bool:
        """Whether the design has ended: a final status never changes again."""
        return not ALLOWED[self]


# status → the statuses a compare-and-set may move it to (itself: other columns change, the status stays).
ALLOWED: dict[Status, frozenset[Status]] = {
    Status.QUEUED: frozenset({Status.RUNNING, Status.CANCELLED}),  # claimed by a worker; cancelled before it started
    # progress and lease renewal; an outcome; failure; cancel; requeued after a lost lease
    Status.RUNNING: frozenset(Status),
    Status.SUCCEEDED: frozenset(),
    Status.FAILED: frozenset(),
    Status.CANCELLED: frozenset(),
}
UNFINISHED = tuple(status for status in Status if not status.is_final())
