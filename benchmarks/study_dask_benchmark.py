"""Time a study on the service with the Dask backend: 1 and 2 Dask workers on loopback.

    python benchmarks/study_dask_benchmark.py                # 10-node ring, 5 states, its 80 absent edges
    python benchmarks/study_dask_benchmark.py --workers 1 2 --nodes 8

For each worker count a fresh cluster (``dask scheduler`` and ``dask worker --nthreads 1``
processes) and a fresh ``dse serve`` on a temporary SQLite file with ``DSE_DASK_SCHEDULER``
are started; the study is ``POST /studies`` with ``changes: ["add_edge"]`` on the ring of
``benchmarks/study_benchmark.py``, polled until it has finished. Wall time runs from the POST
to the finished document; every candidate is an ordinary design run by a Dask worker.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
TIMEOUT = 3600.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def ring_document(nodes: int, states: int) -> dict:
    sys.path.insert(0, str(HERE))
    from problems import ring_problem

    from dse_engine import Problem, problem_to_document

    ring = ring_problem(nodes, states)
    ids = ring.node_ids
    edges = [(ids[i], ids[(i + 1) % nodes]) for i in range(nodes)]
    return problem_to_document(Problem.build(ring.A, ring.C, edges, node_ids=ids))


def wait_until(condition, what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} did not happen within {timeout:g} s")
        time.sleep(0.2)


def run(document: dict, workers: int, directory: Path) -> dict:
    port, scheduler_port = free_port(), free_port()
    address = f"tcp://127.0.0.1:{scheduler_port}"
    log = (directory / f"log-{workers}.txt").open("ab")
    processes = [
        subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(scheduler_port), "--no-dashboard"],
            stdout=log,
            stderr=log,
        )
    ]
    for index in range(workers):
        processes.append(
            subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--name", f"w{index}", "--nthreads", "1", "--no-dashboard"],
                stdout=log,
                stderr=log,
            )
        )
    environment = {
        **os.environ,
        "DSE_DATABASE_URL": f"sqlite:///{directory / f'dse-{workers}.db'}",
        "DSE_DASK_SCHEDULER": address,
        "DSE_POLL_SECONDS": "0.1",
    }
    processes.append(
        subprocess.Popen([str(BIN / "dse"), "serve", "--port", str(port)], env=environment, stdout=log, stderr=log)
    )
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:

            def ready() -> bool:
                try:
                    return client.get("/ready").status_code == 200
                except httpx.TransportError:
                    return False

            wait_until(ready, "the service with its Dask workers to be ready", timeout=600)
            started = time.perf_counter()
            study = client.post("/studies", json={"problem": document, "changes": ["add_edge"]}).json()
            answer: dict = {}

            def finished() -> bool:
                answer.update(client.get(f"/studies/{study['id']}").json())
                return answer["status"] in ("succeeded", "failed", "cancelled")

            wait_until(finished, "the study", timeout=TIMEOUT)
            seconds = time.perf_counter() - started
        outcomes: dict[str, int] = {}
        for result in answer["results"]:
            outcomes[result["outcome"]] = outcomes.get(result["outcome"], 0) + 1
        return {
            "dask_workers": workers,
            "candidates": answer["progress"]["total"],
            "seconds": seconds,
            "outcomes": outcomes,
            "load": os.getloadavg()[0],
        }
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
        log.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", type=int, default=10)
    parser.add_argument("--states", type=int, default=5)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    document = ring_document(args.nodes, args.states)
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        for workers in args.workers:
            rows.append(run(document, workers, Path(directory)))
            print(json.dumps(rows[-1]), flush=True)
    first = rows[0]["seconds"]
    print(f"\n{'Dask workers':>12} {'candidates':>10} {'wall s':>9} {'speed-up':>9}  load  outcomes")
    for row in rows:
        print(
            f"{row['dask_workers']:>12} {row['candidates']:>10} {row['seconds']:>9.1f} {first / row['seconds']:>8.2f}×"
            f"  {row['load']:.1f}  {row['outcomes']}"
        )


if __name__ == "__main__":
    main()
