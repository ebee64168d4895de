"""The Dask distributed backend on a real local cluster: ``dask scheduler`` and two
``dask worker`` processes started here, the service in-process, a SQLite file as
the database. Designs run, a running one is cancelled, and a Dask worker killed
with SIGKILL mid-design leaves the design to finish once, on the other worker."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from service_problems import ENDLESS, quick, stubborn
from service_support import DaskCluster, wait_for, wait_iterating, wait_status
from sqlalchemy import func, select

from dse_engine import DesignLimits, ProblemDocument
from service.db.database import Database
from service.db.models import Design, DesignIteration, GainMatrix
from service.db.types import utc_now
from service.jobs import remote
from service.store.repository import DesignStore

# The task renews its own lease; a longer one than the other tests' leaves room for
# a busy worker thread (the SDP holds the GIL in stretches) without a false requeue.
DASK_CLOCKS = {"heartbeat_seconds": 0.25, "lease_seconds": 3.0}


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    cluster = DaskCluster(tmp_path, workers=2)
    yield cluster
    cluster.stop()


def test_designs_run_on_the_dask_workers_and_a_running_one_is_cancelled(
    cluster: DaskCluster, make_client, database: Database
) -> None:
    client = make_client(dask_scheduler=cluster.address, **DASK_CLOCKS)
    wait_for(lambda: client.get("/ready").json().get("workers_alive") == 2, "/ready to see both workers")
    ids = [client.post("/designs", json=quick(a=1.0 + k / 10)).json()["id"] for k in range(4)]
    for design_id in ids:
        done = wait_status(client, design_id, "succeeded", "failed")
        assert done["status"] == "succeeded" and done["outcome"] == "feasible" and done["attempt"] == 1, done
        assert client.get(f"/designs/{design_id}/gains").json()["verification"]["passed"]
    with database.reading() as session:
        for design_id in ids:
            # One set of gains per design, history of attempt 1 only: each ran exactly once.
            rows = session.scalar(select(func.count()).where(GainMatrix.design_id == design_id))
            assert rows == 1 + 2 + 2  # W, two L_i, two M_ij
            attempts = session.scalars(
                select(DesignIteration.attempt).where(DesignIteration.design_id == design_id).distinct()
            ).all()
            assert attempts == [1]

    running = client.post("/designs", json=ENDLESS).json()["id"]
    wait_iterating(client, running)
    assert client.post(f"/designs/{running}/cancel").status_code == 202
    stopped = wait_status(client, running, "cancelled", "succeeded", "failed")
    assert stopped["status"] == "cancelled" and stopped["message"].startswith("Cancelled after")
    # The cluster is free again.
    after = client.post("/designs", json=quick(a=1.45)).json()["id"]
    assert wait_status(client, after, "succeeded", "failed")["status"] == "succeeded"


def test_a_dask_worker_killed_mid_design_leaves_the_design_to_run_once_more(
    cluster: DaskCluster, make_client, database: Database
) -> None:
    client = make_client(dask_scheduler=cluster.address, **DASK_CLOCKS)
    design_id = client.post("/designs", json=stubborn(150)).json()["id"]
    wait_iterating(client, design_id)
    with database.reading() as session:
        owner = session.get(Design, design_id).worker_id
    victim = next(name for name in cluster.workers if owner.startswith(f"dask-{name}-"))
    cluster.kill_worker(victim)

    done = wait_status(client, design_id, "succeeded", "failed")
    assert done["status"] == "succeeded" and done["outcome"] == "not_found", done
    assert done["attempt"] == 2 and "heartbeat stopped" in done["error"]
    survivor = next(name for name in cluster.workers if name != victim)
    with database.reading() as session:
        assert session.get(Design, design_id).worker_id.startswith(f"dask-{survivor}-")
    history = client.get(f"/designs/{design_id}/history").json()
    assert history["attempt"] == 2
    assert [row["index"] for row in history["iterations"]] == list(range(151))


def test_a_second_execution_of_the_same_task_writes_nothing(database: Database, database_url: str) -> None:
    """What Dask does after a worker dies: run the same task again. The copy finds the
    run taken over by the first execution and drops out; the result stays single."""
    document = ProblemDocument.model_validate(quick())
    design_id = DesignStore(database).submit(document, None, utc_now(), limits=DesignLimits()).design.id
    claim = DesignStore(database).claim_next("dask-dispatch-token", utc_now())
    assert remote.run_design(database_url, claim, 0.25) == remote.DONE
    with database.reading() as session:
        first = session.get(Design, design_id)
        gains_before = session.scalar(select(func.count()).where(GainMatrix.design_id == design_id))
        history_before = session.scalar(select(func.count()).where(DesignIteration.design_id == design_id))
    assert first.status == "succeeded" and first.attempt == 1 and gains_before == 5

    assert remote.run_design(database_url, claim, 0.25) == remote.DROPPED
    with database.reading() as session:
        again = session.get(Design, design_id)
        assert (again.status, again.finished_at, again.worker_id) == (first.status, first.finished_at, first.worker_id)
        assert session.scalar(select(func.count()).where(GainMatrix.design_id == design_id)) == gains_before
        assert session.scalar(select(func.count()).where(DesignIteration.design_id == design_id)) == history_before
