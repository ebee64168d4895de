"""What the stores return: plain frozen records, never ORM rows, each with its one row mapper.

Like procrastinate's ``jobs.Job.from_row``, a record is built from its row in one place, and what
follows from a row is said once, here: whether a design has gains (:attr:`DesignRecord.has_gains`)
and a study's status (:func:`study_status`), which is not stored but follows from its designs.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, fields
from datetime import datetime
from enum import StrEnum
from typing import Any, Self

from dse_engine import DesignResult, IterationRecord, Outcome
from service.status import Status

# The result's fields that the designs row holds, beside ``outcome`` (a cancelled design has none) and
# the history and gains (rows of their own). A running design has set some of them so far, a queued one none.
REPORTED_FIELDS = tuple(name for name in DesignResult.model_fields if name not in ("outcome", "history", "gains"))


def _from_row(cls: type[Any], row: Any, **values: Any) -> Any:
    """The record ``cls`` of ``row``: each field the attribute of the same name, unless given in ``values``."""
    return cls(**{field.name: getattr(row, field.name) for field in fields(cls) if field.name not in values}, **values)


@dataclass(frozen=True)
class DesignRecord:
    """A design as its row holds it: the problem document it was submitted with, its status and its result so far."""

    id: int
    status: Status
    attempt: int  # the run number: 1 for the first run, one more each time it is requeued
    problem: dict[str, Any]  # the validated problem document, options included
    cancel_requested: bool
    worker_id: str | None
    heartbeat_at: datetime | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    outcome: str | None  # the engine's Outcome once succeeded; None while unfinished, failed or cancelled
    message: str | None
    iterations: int | None
    seconds: float | None
    stop_reason: str | None
    start: str | None
    objective_lower_bound: float | None
    verification: dict[str, Any] | None
    certificate: dict[str, Any] | None
    performance: dict[str, Any] | None
    error: str | None  # why it failed, or why an earlier attempt was run again
    study_id: int | None
    study_change: dict[str, Any] | None  # a study candidate's change; None for the study's base problem

    @classmethod
    def from_row(cls, row: Any) -> Self:
        return _from_row(cls, row, status=Status(row.status))

    @property
    def has_gains(self) -> bool:
        """Whether verified gains can be fetched: the design succeeded with outcome feasible."""
        return self.status is Status.SUCCEEDED and self.outcome == Outcome.FEASIBLE.value


@dataclass(frozen=True)
class RecordedIteration:
    """One history row of a run: the engine's record and when it was stored."""

    record: IterationRecord
    recorded_at: datetime

    @classmethod
    def from_row(cls, row: Any) -> Self:
        return cls(IterationRecord.model_validate(row, from_attributes=True), row.recorded_at)


def study_status(cancel_requested: bool, designs: Iterable[tuple[Status, int]]) -> Status:
    """A study's status from its designs' (status, attempt): queued until one of them starts, running while
    any is unfinished, then succeeded, or cancelled when a cancel was asked for."""
    designs = list(designs)
    if all(status.is_final() for status, _ in designs):
        return Status.CANCELLED if cancel_requested else Status.SUCCEEDED
    untouched = all(status is Status.QUEUED and attempt == 1 for status, attempt in designs)
    return Status.QUEUED if untouched else Status.RUNNING


@dataclass(frozen=True)
class StudyRecord:
    """A study with its designs: the base problem's first, then one per candidate in the order of the changes."""

    id: int
    problem: dict[str, Any]  # the base problem document, whole
    changes: list[Any]  # the request's changes, as sent
    objective: str
    total: int  # candidates, the base design not counted
    request_hash: str
    cancel_requested: bool
    created_at: datetime
    designs: tuple[DesignRecord, ...]

    @classmethod
    def from_row(cls, row: Any, designs: Iterable[DesignRecord]) -> Self:
        return _from_row(cls, row, designs=tuple(designs))

    @property
    def status(self) -> Status:
        return study_status(self.cancel_requested, ((design.status, design.attempt) for design in self.designs))


class MessageStatus(StrEnum):
    PENDING = "pending"  # due at next_attempt_at
    DELIVERED = "delivered"  # a 2xx answered
    FAILED = "failed"  # every attempt failed, or the endpoint answered 410 Gone


@dataclass(frozen=True)
class EndpointRecord:
    """A URL that receives signed event messages; ``secret`` signs them and is shown once, when it is made."""

    id: int
    url: str
    events: tuple[str, ...]
    study_designs: bool  # design.finished also for the designs of studies
    secret: str
    enabled: bool
    disabled_reason: str | None
    created_at: datetime

    @classmethod
    def from_row(cls, row: Any) -> Self:
        return _from_row(cls, row, events=tuple(row.events))


@dataclass(frozen=True)
class AttemptRecord:
    """One POST of a message: its HTTP status or the transport error, and when the next one is due."""

    number: int
    attempted_at: datetime
    status_code: int | None
    error: str | None
    seconds: float
    next_retry_at: datetime | None

    @classmethod
    def from_row(cls, row: Any) -> Self:
        return _from_row(cls, row)


@dataclass(frozen=True)
class DeliveryRecord:
    """One message of an endpoint with its attempts in order."""

    id: str
    type: str
    status: MessageStatus
    created_at: datetime
    next_attempt_at: datetime | None
    finished_at: datetime | None
    error: str | None  # why it failed for good
    attempts: tuple[AttemptRecord, ...]

    @classmethod
    def from_row(cls, row: Any, attempts: Iterable[Any]) -> Self:
        return _from_row(
            cls,
            row,
            status=MessageStatus(row.status),
            attempts=tuple(AttemptRecord.from_row(attempt) for attempt in attempts),
        )
