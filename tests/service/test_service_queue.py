"""The queue's transitions on a real SQLite file, with the clock passed in (no sleeping)."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest
from service_problems import quick
from sqlalchemy import select

from dse_engine import DesignLimits, DesignResult, Gains, IterationRecord, Outcome, ProblemDocument
from service.db.database import Database
from service.db.models import Design, GainMatrix
from service.db.types import utc_now
from service.status import ALLOWED, Status
from service.store.problems import accepted_problem
from service.store.repository import DesignStore, TransitionError, compare_and_set

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL

LEASE = timedelta(seconds=30)


def submit(database: Database, key: str | None = None) -> int:
    document = ProblemDocument.model_validate(quick())
    return DesignStore(database).submit(document, key, utc_now(), limits=DesignLimits()).design.id


def row(database: Database, design_id: int) -> Design:
    with database.reading() as session:
        return session.get(Design, design_id)


def test_claims_take_the_oldest_queued_design_once(database: Database) -> None:
    first, second = submit(database), submit(database)
    now = utc_now()
    claim = DesignStore(database).claim_next("w1", now)
    assert (claim.design_id, claim.attempt) == (first, 1)
    assert DesignStore(database).claim_next("w2", now).design_id == second
    assert DesignStore(database).claim_next("w3", now) is None
    running = row(database, first)
    assert running.status == Status.RUNNING and running.worker_id == "w1"
    assert running.heartbeat_at == now


def test_a_transition_from_the_wrong_state_fails_loudly(database: Database) -> None:
    design_id = submit(database)
    with pytest.raises(TransitionError, match="no longer running"), database.writing() as session:
        compare_and_set(
            session,
            design_id,
            expected_status=Status.RUNNING,
            expected_attempt=1,
            to=Status.SUCCEEDED,
        )
    assert row(database, design_id).status == Status.QUEUED


def test_a_stale_design_is_requeued_then_failed_after_max_attempts(database: Database) -> None:
    design_id = submit(database)
    start = utc_now()
    claim = DesignStore(database).claim_next("w1", start)

    # Within the lease nothing happens; a live worker's heartbeat renews it.
    assert DesignStore(database).requeue_abandoned(start + LEASE / 2, "gone", stale_after=LEASE) == []
    DesignStore(database).heartbeat(["w1"], start + LEASE)
    assert DesignStore(database).requeue_abandoned(start + LEASE * 1.5, "gone", stale_after=LEASE) == []

    later = start + LEASE * 3
    requeued = DesignStore(database).requeue_abandoned(
        later, "its heartbeat stopped", stale_after=LEASE, max_attempts=2
    )
    assert requeued == [design_id]
    again = row(database, design_id)
    assert (again.status, again.attempt, again.worker_id) == (Status.QUEUED, 2, None)
    assert "Attempt 1 stopped (its heartbeat stopped)" in again.error

    # The first worker comes back late: its writes no longer match (status, attempt).
    record = IterationRecord(
        index=0,
        objective=None,
        complementarity_gap=7.3,
        spectral_radius=0.5,
        nmi_max_eigenvalue=-2.3,
        solver_status="optimal",
        seconds=0.01,
    )
    with pytest.raises(TransitionError):
        DesignStore(database).record(claim, record, later)
    with pytest.raises(TransitionError):
        DesignStore(database).cancel_requested(claim)

    second = DesignStore(database).claim_next("w2", later)
    assert second.attempt == 2
    DesignStore(database).requeue_abandoned(
        later + LEASE * 2, "its heartbeat stopped", stale_after=LEASE, max_attempts=2
    )
    failed = row(database, design_id)
    assert failed.status == Status.FAILED and failed.finished_at is not None
    assert "Gave up after 2 attempt(s)" in failed.error


def test_an_abandoned_design_with_a_cancel_request_ends_cancelled(database: Database) -> None:
    design_id = submit(database)
    now = utc_now()
    DesignStore(database).claim_next("w1", now)
    DesignStore(database).request_cancel(design_id, now)
    assert row(database, design_id).cancel_requested
    DesignStore(database).requeue_abandoned(now, "worker died", worker_ids=["w1"], max_attempts=3)
    assert row(database, design_id).status == Status.CANCELLED


def test_a_late_result_is_dropped_whole(database: Database) -> None:
    design_id = submit(database)
    now = utc_now()
    claim = DesignStore(database).claim_next("w1", now)
    problem = accepted_problem(claim.document)
    gains = Gains(W=np.full((2, 2), 0.5), L=(np.ones((1, 1)), np.ones((1, 1))), M=(np.eye(1), np.eye(1)))
    result = DesignResult(outcome=Outcome.FEASIBLE, message="found", gains=gains.to_document(problem))
    DesignStore(database).requeue_abandoned(now, "worker died", worker_ids=["w1"])
    with pytest.raises(TransitionError):
        DesignStore(database).finish(claim, problem, result, now)
    with database.reading() as session:
        assert session.scalars(select(GainMatrix).where(GainMatrix.design_id == design_id)).all() == []
    assert row(database, design_id).status == Status.QUEUED


def test_cancel_of_a_queued_design_is_immediate(database: Database) -> None:
    design_id = submit(database)
    cancelled = DesignStore(database).request_cancel(design_id, utc_now())
    assert cancelled.status == Status.CANCELLED and cancelled.started_at is None
    assert DesignStore(database).claim_next("w1", utc_now()) is None


def test_the_transition_table_covers_every_status_and_refuses_what_it_does_not_list(database: Database) -> None:
    assert set(ALLOWED) == set(Status)
    assert all(not ALLOWED[status] for status in Status if status.is_final())  # a finished design never changes again
    design_id = submit(database)
    with database.writing() as session, pytest.raises(ValueError, match="queued cannot become succeeded"):
        compare_and_set(session, design_id, expected_status=Status.QUEUED, expected_attempt=1, to=Status.SUCCEEDED)
    assert row(database, design_id).status == Status.QUEUED
