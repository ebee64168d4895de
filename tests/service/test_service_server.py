"""The real server (``dse serve`` under uvicorn) over HTTP: restarts and a crash."""

from __future__ import annotations

import os
import signal
from pathlib import Path

from service_problems import ENDLESS, quick, stubborn
from service_support import wait_for, wait_iterating, wait_status

from service.config import Settings
from service.jobs.pool import worker_blas_threads

# Iterations of the designs a test interrupts: a few seconds of work, so that each is surely
# still running when it is interrupted; the test then waits for the whole run once more.
INTERRUPTED_ITERATIONS = 100


def workers(server) -> list[int]:
    """Pids of the server's worker processes (not multiprocessing's resource tracker)."""
    return [pid for pid in server.children() if b"resource_tracker" not in Path(f"/proc/{pid}/cmdline").read_bytes()]


def test_queued_designs_survive_a_restart_and_then_finish(start_server) -> None:
    server = start_server(workers=1)
    busy = server.client.post("/designs", json=ENDLESS).json()["id"]
    wait_iterating(server.client, busy)
    waiting = [server.client.post("/designs", json=quick(a)).json()["id"] for a in (1.1, 1.3)]
    assert {server.client.get(f"/designs/{i}").json()["status"] for i in waiting} == {"queued"}
    server.stop()  # SIGTERM: a graceful shutdown

    server = start_server(workers=2)
    for design_id in waiting:
        done = wait_status(server.client, design_id, "succeeded", "failed")
        assert done["status"] == "succeeded" and done["outcome"] == "feasible"
        assert done["attempt"] == 1
    # The design interrupted by the shutdown runs again as its second attempt.
    resumed = wait_iterating(server.client, busy)
    assert resumed["attempt"] == 2 and "server stopped" in resumed["error"]
    assert server.client.post(f"/designs/{busy}/cancel").status_code == 202
    assert wait_status(server.client, busy, "cancelled")["attempt"] == 2


def test_a_design_running_when_the_server_is_killed_completes_after_restart(start_server) -> None:
    server = start_server(workers=1)
    design_id = server.client.post("/designs", json=stubborn(INTERRUPTED_ITERATIONS)).json()["id"]
    wait_iterating(server.client, design_id)
    workers = server.children()
    server.kill()  # SIGKILL: no shutdown code runs

    # Orphaned workers notice that their server is gone and exit on their own.
    wait_for(lambda: not any(os.path.exists(f"/proc/{pid}") for pid in workers), "orphans to exit")

    server = start_server(workers=1)
    done = wait_status(server.client, design_id, "succeeded", "failed")
    assert done["status"] == "succeeded" and done["outcome"] == "not_found"
    assert done["attempt"] == 2 and "heartbeat stopped" in done["error"]
    history = server.client.get(f"/designs/{design_id}/history").json()
    assert history["attempt"] == 2
    assert [row["index"] for row in history["iterations"]] == list(range(INTERRUPTED_ITERATIONS + 1))


def test_a_worker_stopped_mid_design_is_replaced_and_the_design_runs_again(start_server) -> None:
    """SIGTERM from outside (an operator, a supervisor) is no fault of the design's; a worker killed by another
    signal fails its design (test_service_memory.py)."""
    server = start_server(workers=1)
    design_id = server.client.post("/designs", json=stubborn(INTERRUPTED_ITERATIONS)).json()["id"]
    wait_iterating(server.client, design_id)
    (worker,) = workers(server)
    os.kill(worker, signal.SIGTERM)

    done = wait_status(server.client, design_id, "succeeded", "failed")
    assert done["status"] == "succeeded" and done["attempt"] == 2
    assert f"exited with code {-signal.SIGTERM}" in done["error"]
    assert server.client.get("/ready").json()["workers_alive"] == 1


def test_each_worker_gets_the_blas_threads_asked_for(start_server) -> None:
    server = start_server(workers=2, worker_blas_threads=3)
    wait_for(lambda: len(workers(server)) == 2, "two workers")
    for pid in workers(server):
        environment = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
        assert b"OPENBLAS_NUM_THREADS=3" in environment


def test_by_default_the_workers_share_the_cores_unless_the_environment_decides() -> None:
    assert worker_blas_threads(Settings(workers=2), {}, cores=8) == 4
    assert worker_blas_threads(Settings(workers=4), {}, cores=2) == 1
    assert worker_blas_threads(Settings(workers=2), {"OPENBLAS_NUM_THREADS": "6"}, cores=8) is None
    assert worker_blas_threads(Settings(workers=2, worker_blas_threads=5), {"OPENBLAS_NUM_THREADS": "6"}, 8) == 5


def test_ready_means_every_worker_has_warmed_up_its_design_stack(start_server) -> None:
    """/ready counts a worker only once it has run its warm-up design (first use of the design stack takes seconds
    in a fresh process), so that a design submitted then starts at once."""
    server = start_server(workers=2)
    wait_for(lambda: server.client.get("/ready").status_code == 200, "/ready")
    assert server.client.get("/ready").json()["workers_alive"] == 2
    log = server.log_path.read_text()
    assert log.count("warmed up in") == 2, log
