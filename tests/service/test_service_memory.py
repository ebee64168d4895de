"""A design that needs more memory than its worker may hold ends failed, naming the cap; the machine, the API, the
other designs and the worker pool carry on. A worker killed by a signal fails its design instead of running it
again. The memory settings: each worker's share of the machine (DSE_WORKER_MEMORY_MB) and what a design plans for
(DSE_DESIGN_MEMORY_MB), which the worker that runs it decides. Real servers and worker processes, on SQLite and on
PostgreSQL."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from service_problems import quick, stubborn
from service_support import wait_for, wait_iterating, wait_status
from test_service_server import INTERRUPTED_ITERATIONS, workers

from dse_engine import DesignOptions, ProblemDocument, paper_document, problem_to_document
from dse_engine.model.limits import DEFAULT_MEMORY_BUDGET_MB, machine_memory_mb
from dse_engine.model.options import NoiseSpec
from service.config import Settings
from service.db.database import Database
from service.db.types import utc_now
from service.jobs import worker
from service.store.problems import accepted_problem, limits_document, run_limits
from service.store.repository import DesignStore

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from big_plants import relative_ring

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL

WORKER_MEMORY_MB = 1024


def ring_document() -> dict:
    """A min_variance block-diagonal design at N·n_x = 200 (10 agents in a ring): about 9 GB if nothing stops it."""
    options = DesignOptions(
        objective="min_variance", lyapunov="block_diagonal", noise=NoiseSpec(process=1.0, measurement=1.0)
    )
    return problem_to_document(relative_ring(10, options))


def data_caps(server) -> list[str]:
    """The RLIMIT_DATA (soft) of each worker of ``server``, from /proc/<pid>/limits: bytes, or "unlimited"."""
    caps = []
    for pid in workers(server):
        (line,) = [line for line in Path(f"/proc/{pid}/limits").read_text().splitlines() if "Max data size" in line]
        caps.append(line.split()[3])
    return caps


def capped(server, count: int) -> bool:
    """Whether ``server`` has ``count`` workers, each capped (once its imports are done) at WORKER_MEMORY_MB."""
    return data_caps(server) == [str(WORKER_MEMORY_MB * 2**20)] * count


@pytest.mark.slow  # designs the paper's G_b beside it
def test_a_design_over_the_worker_memory_fails_and_the_server_carries_on(start_server) -> None:
    # The planner's budget is set far above the cap, so that nothing is skipped for its estimate: the cap itself
    # must stop the design.
    server = start_server(workers=2, worker_memory_mb=WORKER_MEMORY_MB, design_memory_mb=100_000)
    client = server.client
    wait_for(lambda: capped(server, 2), "two workers, each with its memory capped")

    big = client.post("/designs", json=ring_document()).json()["id"]
    gb = client.post("/designs", json=paper_document("gb")).json()["id"]

    def big_ended() -> bool:
        # The API answers while the design runs into the cap.
        assert client.get("/health").status_code == 200
        assert client.get("/designs").status_code == 200
        return client.get(f"/designs/{big}").json()["status"] in ("succeeded", "failed", "cancelled")

    wait_for(big_ended, f"design {big} to end")
    failed = client.get(f"/designs/{big}").json()
    assert failed["status"] == "failed", failed
    assert f"{WORKER_MEMORY_MB} MB (DSE_WORKER_MEMORY_MB)" in failed["error"]
    assert failed["attempt"] == 1  # not run again

    done = wait_status(client, gb, "succeeded", "failed")
    assert done["status"] == "succeeded" and done["outcome"] == "feasible", done
    gains = client.get(f"/designs/{gb}/gains").json()
    assert gains["verification"]["passed"] and gains["verification"]["spectral_radius"] < 1

    wait_for(lambda: client.get("/ready").json().get("workers_alive") == 2, "the pool back to two workers")
    wait_for(lambda: capped(server, 2), "the new worker's memory capped")
    after = client.post("/designs", json=quick()).json()["id"]
    assert wait_status(client, after, "succeeded", "failed")["outcome"] == "feasible"
    assert client.get("/designs").status_code == 200


def test_a_worker_killed_by_a_signal_fails_its_design_and_is_replaced(start_server) -> None:
    server = start_server(workers=1, worker_memory_mb=WORKER_MEMORY_MB)
    design_id = server.client.post("/designs", json=stubborn(INTERRUPTED_ITERATIONS)).json()["id"]
    wait_iterating(server.client, design_id)
    (killed,) = workers(server)
    os.kill(killed, signal.SIGKILL)  # as the kernel's out-of-memory killer does

    failed = wait_status(server.client, design_id, "succeeded", "failed", "queued")
    assert failed["status"] == "failed" and failed["attempt"] == 1, failed
    assert "killed by signal 9 (SIGKILL, usually the kernel's out-of-memory killer)" in failed["error"]

    following = server.client.post("/designs", json=quick()).json()["id"]
    assert wait_status(server.client, following, "succeeded", "failed")["outcome"] == "feasible"
    assert server.client.get("/ready").json()["workers_alive"] == 1
    assert killed not in workers(server)
    assert server.client.get(f"/designs/{design_id}").json()["status"] == "failed"  # and it stays so


def test_a_memory_error_in_the_numerics_ends_the_design_failed_naming_the_cap(database: Database, monkeypatch) -> None:
    designs = DesignStore(database)
    document = ProblemDocument.model_validate(quick())
    design_id = designs.submit(document, None, utc_now(), limits=Settings().design_limits).design.id
    claim = designs.claim_next("w1", utc_now())

    def needs_too_much(*args, **kwargs):
        return np.ones(2**50)  # 8 PiB: no machine has it, so numpy raises MemoryError

    monkeypatch.setattr(worker, "design", needs_too_much)
    worker.run_claimed(designs, claim, lambda: False, memory_mb=WORKER_MEMORY_MB)
    failed = designs.get(design_id)
    assert failed.status == "failed"
    assert f"budget of {WORKER_MEMORY_MB} MB (DSE_WORKER_MEMORY_MB)" in failed.error


def test_the_memory_budget_is_the_running_workers_not_the_stored_one() -> None:
    stored = limits_document(Settings(worker_memory_mb=4096, design_memory_mb=3000).design_limits)
    assert stored["memory_budget_mb"] == 3000  # what the accepting server planned for
    problem = accepted_problem(quick())
    assert run_limits(problem, stored, 700).memory_budget_mb == 700  # the running worker's own
    assert run_limits(problem, stored).memory_budget_mb == DEFAULT_MEMORY_BUDGET_MB  # this machine's default
    assert run_limits(problem, None, 700).memory_budget_mb == 700


def test_by_default_each_worker_gets_a_share_of_the_machine_and_a_design_what_its_baseline_leaves() -> None:
    assert Settings(workers=2).worker_memory_mb == max(512, int(0.75 * machine_memory_mb() / 2))
    assert Settings(workers=10_000).worker_memory_mb == 512
    assert Settings(worker_memory_mb=1024).design_budget_mb == 1024 - 350
    assert Settings(worker_memory_mb=1024).design_limits.memory_budget_mb == 1024 - 350
    assert Settings(worker_memory_mb=1024, design_memory_mb=100_000).design_limits.memory_budget_mb == 100_000
    with pytest.raises(ValueError, match="worker_memory_mb"):
        Settings(worker_memory_mb=100)
