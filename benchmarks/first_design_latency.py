"""How long a design waits for the machinery around it: the command line end to end, and a server's first design.

    python benchmarks/first_design_latency.py            # 3 runs of each
    python benchmarks/first_design_latency.py --runs 5

- ``dse design`` of the paper's G_b, as a fresh process, against the design's own ``seconds`` (its result):
  the goal is a process within 2× of the design's work. Beside it, a fresh ``python -c "import cvxpy"``: the
  solver stack's own import, which every local design pays and no change to dse can remove. The command's CPU
  time too: compare a run after ``make`` with one after deleting the project's ``__pycache__`` folders to see
  what compiling its own packages at install saves where ``PYTHONDONTWRITEBYTECODE=1`` is set.
- ``dse serve`` with one worker on a fresh SQLite file: the time from ``/ready`` answering 200 to the first design's
  ``started_at`` (submitted right after), and from the server's start to ``/ready``. The goal: a first design
  started within 1 s of ``/ready``; the worker warms up (one tiny design) before it counts as ready.
Each figure is printed per run, then min / median / max.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import httpx

DSE = Path(sys.executable).with_name("dse")


def paper_gb(directory: Path) -> Path:
    subprocess.run([str(DSE), "example", "paper", "--case", "gb", "--write-dir", str(directory)], check=True)
    return next(directory.glob("*gb*.json"))


def command_line(problem: Path, directory: Path) -> tuple[float, float, float]:
    """Wall time of ``dse design``, its CPU time (user + system, less sensitive to a shared machine's load), and
    the design's own seconds."""
    output = directory / "result.json"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    subprocess.run([str(DSE), "design", str(problem), "-q", "-o", str(output)], check=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu, json.loads(output.read_text())["seconds"]


def solver_import() -> float:
    """Wall time of a fresh interpreter that imports cvxpy (which loads numpy, scipy and scipy.stats) and exits."""
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import cvxpy"], check=True)
    return time.perf_counter() - started


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def first_design(problem: Path, directory: Path) -> tuple[float, float]:
    """Seconds from the server's start to /ready, and from /ready to the first design's start."""
    port = free_port()
    environment = {**os.environ, "DSE_DATABASE_URL": f"sqlite:///{directory / 'dse.db'}", "DSE_WORKERS": "1"}
    with (directory / "server.log").open("ab") as log:
        started = time.perf_counter()
        server = subprocess.Popen([str(DSE), "serve", "--port", str(port)], env=environment, stdout=log, stderr=log)
        try:
            client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
            while True:
                try:
                    if client.get("/ready").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                time.sleep(0.05)
            ready_wall = time.time()
            to_ready = time.perf_counter() - started
            design_id = client.post("/designs", json=json.loads(problem.read_text())).json()["id"]
            while (design := client.get(f"/designs/{design_id}").json())["started_at"] is None:
                time.sleep(0.02)
            started_at = datetime.fromisoformat(design["started_at"]).timestamp()
            return to_ready, started_at - ready_wall
        finally:
            server.terminate()
            server.wait(timeout=30)


def summary(name: str, values: list[float]) -> str:
    return f"{name}: min {min(values):.2f}  median {statistics.median(values):.2f}  max {max(values):.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    runs = parser.parse_args().runs
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        problem = paper_gb(directory)
        ratios, walls, cpus, works, solver, to_ready, to_start = [], [], [], [], [], [], []
        for run in range(runs):
            wall, cpu, work = command_line(problem, directory)
            walls.append(wall)
            cpus.append(cpu)
            works.append(work)
            ratios.append(wall / work)
            solver.append(solver_import() / work)
            server_dir = directory / f"server-{run}"
            server_dir.mkdir()
            ready, start = first_design(problem, server_dir)
            to_ready.append(ready)
            to_start.append(start)
            print(
                f"run {run + 1}: dse design {wall:.2f} s for {work:.2f} s of design ({wall / work:.1f}×);"
                f" server ready after {ready:.2f} s, first design started {start:.2f} s after /ready"
            )
        print(summary("dse design, s", walls))
        print(summary("dse design CPU, s", cpus))
        print(summary("its design's seconds", works))
        print(summary("process / design", ratios))
        print(summary("import cvxpy alone / design", solver))
        print(summary("server start → /ready, s", to_ready))
        print(summary("/ready → first design started, s", to_start))


if __name__ == "__main__":
    main()
