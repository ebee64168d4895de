"""Load test of the service on loopback: many clients submit tiny designs and poll them to the end.

By default it starts ``dse serve`` itself (a temporary SQLite file, API keys on, one key
per client) and stops it afterwards; ``--url`` aims it at a server already running on
this machine instead. The run is bounded: ``--designs`` submissions in all, and at
most ``--timeout`` seconds before it gives up and reports what was still unfinished.

It checks that every submission was accepted, that every accepted design finished
(none lost) and that none ran twice (attempt 1, one history, one set of gains), then
prints those counts and the latency percentiles of each GET endpoint. Exit status 1
when a design was lost or ran twice.

    python benchmarks/load.py                     # 200 designs, 20 clients, 2 workers
    python benchmarks/load.py --designs 400 --clients 40 --workers 2
    python benchmarks/load.py --url http://127.0.0.1:8000 --key KEY
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx

FINISHED = {"succeeded", "failed", "cancelled"}
POLL_SECONDS = 0.2


def tiny_problem(k: int) -> dict[str, Any]:
    """A scalar unstable plant seen by two nodes that talk both ways: designed in one iteration."""
    return {
        "system": {"A": [[1.05 + (k % 50) / 100]]},
        "nodes": [{"id": "1", "C": [[1.0]]}, {"id": "2", "C": [[0.5]]}],
        "edges": [{"source": "1", "target": "2"}, {"source": "2", "target": "1"}],
    }


@dataclass
class Tally:
    latencies: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    accepted: dict[int, str] = field(default_factory=dict)  # design id → the key that submitted it
    refused: list[str] = field(default_factory=list)
    final: dict[int, dict[str, Any]] = field(default_factory=dict)
    twice: list[str] = field(default_factory=list)


async def timed(tally: Tally, name: str, call: Any) -> httpx.Response:
    start = time.perf_counter()
    response = await call
    tally.latencies[name].append(time.perf_counter() - start)
    return response


async def run_client(base_url: str, key: str | None, designs: list[int], tally: Tally, deadline: float) -> None:
    headers = {"Authorization": f"Bearer {key}"} if key else {}
    async with httpx.AsyncClient(base_url=base_url, headers=headers, timeout=30) as client:
        mine = []
        for k in designs:
            response = await timed(tally, "POST /designs", client.post("/designs", json=tiny_problem(k)))
            if response.status_code == 202:
                design_id = response.json()["id"]
                tally.accepted[design_id] = key or ""
                mine.append(design_id)
            else:
                tally.refused.append(f"{response.status_code}: {response.text[:200]}")
        waiting = set(mine)
        while waiting and time.monotonic() < deadline:
            for design_id in sorted(waiting):
                design = (await timed(tally, "GET /designs/{id}", client.get(f"/designs/{design_id}"))).json()
                if design["status"] in FINISHED:
                    waiting.discard(design_id)
                    await check_finished(client, design, tally)
            await timed(tally, "GET /designs", client.get("/designs", params={"limit": 10}))
            await asyncio.sleep(POLL_SECONDS)


async def check_finished(client: httpx.AsyncClient, design: dict[str, Any], tally: Tally) -> None:
    design_id = design["id"]
    tally.final[design_id] = design
    history = (await timed(tally, "GET /designs/{id}/history", client.get(f"/designs/{design_id}/history"))).json()
    indices = [row["index"] for row in history["iterations"]]
    if design["attempt"] != 1 or history["attempt"] != 1 or indices != list(range((design["iterations"] or 0) + 1)):
        tally.twice.append(f"design {design_id}: attempt {design['attempt']}, history indices {indices}")
    if design["status"] == "succeeded" and design["outcome"] == "feasible":
        gains = await timed(tally, "GET /designs/{id}/gains", client.get(f"/designs/{design_id}/gains"))
        if gains.status_code != 200:
            tally.twice.append(f"design {design_id}: gains answered {gains.status_code}")


def stored_results(database_url: str, ids: list[int]) -> list[str]:
    """Straight from the database: one history (attempt 1) and one set of gains per design."""
    from sqlalchemy import create_engine, text

    problems = []
    engine = create_engine(database_url)
    with engine.connect() as connection:
        # Rows, not dict(result): a Result has keys() and would be taken for a mapping.
        attempts = {
            design_id: count
            for design_id, count in connection.execute(
                text("SELECT design_id, COUNT(DISTINCT attempt) FROM design_iterations GROUP BY design_id")
            )
        }
        gains = {
            design_id: count
            for design_id, count in connection.execute(
                text("SELECT design_id, COUNT(*) FROM gain_matrices GROUP BY design_id")
            )
        }
    engine.dispose()
    for design_id in ids:
        if attempts.get(design_id) != 1:
            problems.append(f"design {design_id}: histories of {attempts.get(design_id, 0)} attempts stored")
        if gains.get(design_id) not in (None, 5):  # W, two L_i, two M_ij
            problems.append(f"design {design_id}: {gains[design_id]} gain matrices stored")
    return problems


def percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(fraction * len(ordered)))]


def report(tally: Tally, requested: int, seconds: float, extra_problems: list[str]) -> bool:
    finished = {i for i, d in tally.final.items() if d["status"] in FINISHED}
    completed = sum(1 for d in tally.final.values() if d["status"] == "succeeded")
    lost = sorted(set(tally.accepted) - finished)
    twice = tally.twice + extra_problems
    print(f"designs requested {requested}, accepted {len(tally.accepted)}, refused {len(tally.refused)}")
    print(f"completed {completed} (succeeded), finished otherwise {len(finished) - completed}, lost {len(lost)}")
    print(f"run twice or stored twice: {len(twice)}")
    print(f"wall time {seconds:.1f} s, {len(finished) / seconds:.1f} designs/s")
    print(f"{'endpoint':<28} {'requests':>8} {'p50 ms':>8} {'p95 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    for name, values in sorted(tally.latencies.items()):
        figures = [percentile(values, q) * 1000 for q in (0.50, 0.95, 0.99)] + [max(values) * 1000]
        print(f"{name:<28} {len(values):>8} " + " ".join(f"{figure:>8.1f}" for figure in figures))
    for line in tally.refused[:5] + [f"lost: design {i}" for i in lost[:10]] + twice[:10]:
        print("  " + line)
    return not lost and not twice and len(tally.accepted) == requested


def loopback_only(url: str) -> None:
    host = urlsplit(url).hostname or ""
    try:
        addresses = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except socket.gaierror:
        raise SystemExit(f"error: cannot resolve {host}") from None
    if not all(ipaddress.ip_address(address.split("%")[0]).is_loopback for address in addresses):
        raise SystemExit(f"error: {url} is not a loopback address; this load test runs against this machine only")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_server(
    directory: Path, keys: list[str], workers: int, database_url: str | None
) -> tuple[subprocess.Popen[bytes], str, str]:
    port = free_port()
    database_url = database_url or f"sqlite:///{directory / 'load.db'}"
    env = {
        **os.environ,
        "DSE_DATABASE_URL": database_url,
        "DSE_WORKERS": str(workers),
        "DSE_API_KEYS": ",".join(keys),
        "DSE_POLL_SECONDS": "0.05",
    }
    dse = Path(sys.executable).with_name("dse")
    log = (directory / "server.log").open("ab")
    server = subprocess.Popen([str(dse), "serve", "--port", str(port)], env=env, stdout=log, stderr=log)
    base_url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise SystemExit(f"error: the server exited with code {server.returncode}; see {directory / 'server.log'}")
        try:
            if httpx.get(f"{base_url}/ready", headers={"Authorization": f"Bearer {keys[0]}"}).status_code == 200:
                return server, base_url, database_url
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    server.kill()
    raise SystemExit("error: the server was not ready within 60 s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--designs", type=int, default=200, help="designs to submit in all (default 200)")
    parser.add_argument("--clients", type=int, default=20, help="concurrent clients (default 20)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes of the started server (default 2)")
    parser.add_argument("--timeout", type=float, default=600, help="give up after this many seconds (default 600)")
    parser.add_argument("--url", help="a running server on this machine, instead of starting one")
    parser.add_argument("--key", help="the API key to send to --url, when it has keys")
    parser.add_argument(
        "--database-url",
        help="database of the started server (e.g. an empty PostgreSQL one); default a temporary SQLite file",
    )
    args = parser.parse_args()
    if not 1 <= args.designs <= 10_000 or not 1 <= args.clients <= 200:
        parser.error("--designs must be 1..10000 and --clients 1..200")

    server = None
    database_url = None
    with tempfile.TemporaryDirectory(prefix="dse-load-") as scratch:
        if args.url:
            loopback_only(args.url)
            base_url, keys = args.url.rstrip("/"), [args.key] * args.clients
        else:
            keys = [secrets.token_urlsafe(16) for _ in range(args.clients)]
            server, base_url, database_url = start_server(Path(scratch), keys, args.workers, args.database_url)
            print(f"started dse serve on {base_url} with {args.workers} workers and {args.clients} API keys")
        try:
            shares = [list(range(c, args.designs, args.clients)) for c in range(args.clients)]
            tally = Tally()
            start = time.monotonic()
            deadline = start + args.timeout

            async def everyone() -> None:
                await asyncio.gather(
                    *(run_client(base_url, keys[c], shares[c], tally, deadline) for c in range(args.clients))
                )

            asyncio.run(everyone())
            seconds = time.monotonic() - start
            stored = stored_results(database_url, sorted(tally.accepted)) if database_url else []
        finally:
            if server is not None:
                server.terminate()
                server.wait(timeout=60)
        return 0 if report(tally, args.designs, seconds, stored) else 1


if __name__ == "__main__":
    sys.exit(main())
