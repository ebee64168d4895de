"""The tables. The API's request and response models live in :mod:`service.schemas`.

``designs`` is the job queue's source of truth: its ``status`` column holds a
:class:`service.status.Status` and moves only through the compare-and-set of
:class:`service.store.repository.DesignStore`, the one owner of the design tables.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Boolean, Float, ForeignKey, Index, Integer, LargeBinary, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from service.db.types import UTCDateTime


class Base(DeclarativeBase):
    pass


class Study(Base):
    """A trilemma study: one design per candidate change of a problem, plus one of the problem itself.

    Its status is not stored: it follows from its designs (:func:`service.store.records.study_status`).
    """

    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    problem: Mapped[dict[str, Any]] = mapped_column(JSON)  # the base problem document, whole
    changes: Mapped[list[Any]] = mapped_column(JSON)  # the request's changes, as sent
    objective: Mapped[str] = mapped_column(String(16))
    total: Mapped[int] = mapped_column(Integer)  # candidates, the base design not counted
    request_hash: Mapped[str] = mapped_column(String(64))
    idempotency_key: Mapped[str | None] = mapped_column(String(255), unique=True)
    owner: Mapped[str | None] = mapped_column(String(64), index=True)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)


class Design(Base):
    __tablename__ = "designs"
    __table_args__ = (Index("ix_designs_owner_status", "owner", "status"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    status: Mapped[str] = mapped_column(String(16), index=True)
    # The validated problem document, whole (options included), as the engine's ProblemDocument dumps it.
    problem: Mapped[dict[str, Any]] = mapped_column(JSON)
    # The server's limits when it was submitted (the engine's DesignLimits by field name): the run routes under
    # them, whichever worker runs it and whenever. NULL before revision 0007.
    limits: Mapped[dict[str, int] | None] = mapped_column(JSON)
    request_hash: Mapped[str] = mapped_column(String(64))
    idempotency_key: Mapped[str | None] = mapped_column(String(255), unique=True)
    # Who submitted it: the SHA-256 (hex) of the caller's API key, never the key, or
    # "host:<address>" when the service runs without keys. NULL before revision 0002.
    owner: Mapped[str | None] = mapped_column(String(64))
    # The run number: 1 for the first run, one more each time the design is requeued.
    attempt: Mapped[int] = mapped_column(Integer, default=1)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    worker_id: Mapped[str | None] = mapped_column(String(64))
    heartbeat_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    iterations: Mapped[int | None] = mapped_column(Integer)
    outcome: Mapped[str | None] = mapped_column(String(32))
    stop_reason: Mapped[str | None] = mapped_column(String(32))
    message: Mapped[str | None] = mapped_column(Text)
    seconds: Mapped[float | None] = mapped_column(Float)
    objective_lower_bound: Mapped[float | None] = mapped_column(Float)
    start: Mapped[str | None] = mapped_column(String(32))
    # The engine's Verification, Certificate and Performance, as their models dump them.
    verification: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    certificate: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    performance: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    error: Mapped[str | None] = mapped_column(Text)
    # A study's designs: the candidate's change (the engine's Change), or NULL for the study's base problem.
    study_id: Mapped[int | None] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), index=True)
    study_change: Mapped[dict[str, Any] | None] = mapped_column(JSON)


class DesignIteration(Base):
    """One row of a run's convergence history; ``index`` 0 is the LMI start.

    SQLite REAL is IEEE float64, so the values are stored exactly; they are
    nullable because SQLite turns NaN into NULL.
    """

    __tablename__ = "design_iterations"

    design_id: Mapped[int] = mapped_column(ForeignKey("designs.id", ondelete="CASCADE"), primary_key=True)
    attempt: Mapped[int] = mapped_column(Integer, primary_key=True)
    index: Mapped[int] = mapped_column(Integer, primary_key=True)
    program: Mapped[str] = mapped_column(String(32), server_default="ccl")
    objective: Mapped[float | None] = mapped_column(Float)
    complementarity_gap: Mapped[float | None] = mapped_column(Float)
    spectral_radius: Mapped[float | None] = mapped_column(Float)
    nmi_max_eigenvalue: Mapped[float | None] = mapped_column(Float)
    solver_status: Mapped[str] = mapped_column(String(64))
    seconds: Mapped[float] = mapped_column(Float)
    note: Mapped[str | None] = mapped_column(Text)
    recorded_at: Mapped[datetime] = mapped_column(UTCDateTime)


class GainMatrix(Base):
    """One gain matrix of a feasible design: W, an L_i per node or an M_ij per edge.

    ``values`` holds the entries as little-endian float64 in row-major order, so
    the gains read back are bit-for-bit the ones the worker computed.
    """

    __tablename__ = "gain_matrices"

    design_id: Mapped[int] = mapped_column(ForeignKey("designs.id", ondelete="CASCADE"), primary_key=True)
    position: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(1))  # "W", "L" or "M"
    source: Mapped[str | None] = mapped_column(String(64))  # M: the sending node
    target: Mapped[str | None] = mapped_column(String(64))  # L: its node; M: the receiving node
    rows: Mapped[int] = mapped_column(Integer)
    columns: Mapped[int] = mapped_column(Integer)
    values: Mapped[bytes] = mapped_column(LargeBinary)


class WebhookEndpoint(Base):
    """A URL that receives signed event messages (:mod:`service.webhooks`); the secret signs them."""

    __tablename__ = "webhook_endpoints"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    url: Mapped[str] = mapped_column(Text)
    events: Mapped[list[str]] = mapped_column(JSON)  # event types, e.g. ["design.finished"]
    # design.finished also for the designs of studies (one per candidate); study.finished announces a study once
    study_designs: Mapped[bool] = mapped_column(Boolean, default=False)
    secret: Mapped[str] = mapped_column(String(128))  # "whsec_" + base64; the HMAC key is its decoded bytes
    # The SHA-256 (hex) of the API key that made it, like designs.owner; NULL when the service has no keys.
    owner: Mapped[str | None] = mapped_column(String(64), index=True)
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    disabled_reason: Mapped[str | None] = mapped_column(Text)  # why it stopped receiving (a 410 Gone)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)


class WebhookMessage(Base):
    """The outbox: one event for one endpoint, written in the transaction that made the event happen.

    ``id`` is the ``webhook-id`` header, the same on every attempt. ``body`` is the JSON sent,
    fixed when the event happened so that every attempt signs the same bytes. A pending message
    is due at ``next_attempt_at``; a claim moves that time past the attempt's timeout and
    records ``claim``, so that a process that died mid-send leaves it due again.
    """

    __tablename__ = "webhook_messages"
    __table_args__ = (Index("ix_webhook_messages_status_next_attempt_at", "status", "next_attempt_at"),)

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    endpoint_id: Mapped[int] = mapped_column(ForeignKey("webhook_endpoints.id", ondelete="CASCADE"), index=True)
    type: Mapped[str] = mapped_column(String(32))
    body: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(16))  # a service.store.records.MessageStatus
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    claim: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    error: Mapped[str | None] = mapped_column(Text)  # why it failed for good


class WebhookAttempt(Base):
    """One POST of a message: its HTTP status or the transport error, and when the next one is due."""

    __tablename__ = "webhook_attempts"

    message_id: Mapped[str] = mapped_column(ForeignKey("webhook_messages.id", ondelete="CASCADE"), primary_key=True)
    number: Mapped[int] = mapped_column(Integer, primary_key=True)
    attempted_at: Mapped[datetime] = mapped_column(UTCDateTime)
    status_code: Mapped[int | None] = mapped_column(Integer)
    error: Mapped[str | None] = mapped_column(Text)
    seconds: Mapped[float] = mapped_column(Float)
    next_retry_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
