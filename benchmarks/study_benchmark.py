"""Time a study on the local process pool: a ring of N nodes, every absent edge a candidate.

    python benchmarks/study_benchmark.py                      # 10 nodes, 5 states, 80 candidates, 1 and 2 workers
    python benchmarks/study_benchmark.py --workers 1 2 4 --states 3

The ring i → i+1 (no chord) watches the plant of problems.ring_problem, so it has
N·(N − 1) − N absent edges. Each worker count runs in a fresh process, so the peak
memory (max RSS) of the process that holds the answer is its own; the pool's workers
are children of the forkserver, not of that process, and are not measured. The
speed-up is relative to the first worker count given; the machine's load average is
printed with each run because a shared machine changes the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def measure(nodes: int, states: int, workers: int) -> dict:
    sys.path.insert(0, str(HERE))
    from problems import ring_problem

    from dse_engine import Problem
    from dse_engine.studies.study import study

    ring = ring_problem(nodes, states)
    ids = ring.node_ids
    edges = [(ids[i], ids[(i + 1) % nodes]) for i in range(nodes)]
    problem = Problem.build(ring.A, ring.C, edges, node_ids=ids)
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    document = study(problem, ["add_edge"], workers=workers)
    seconds = time.perf_counter() - started
    outcomes: dict[str, int] = {}
    for result in document.results:
        outcomes[result.outcome.value] = outcomes.get(result.outcome.value, 0) + 1
    return {
        "workers": workers,
        "candidates": document.progress.total,
        "seconds": seconds,
        "outcomes": outcomes,
        "base_rho": document.base.spectral_radius if document.base else None,
        "best": document.best.change.model_dump() if document.best else None,
        "best_rho": document.best.spectral_radius if document.best else None,
        "peak_mb_parent": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        # The machine may be shared: the 1-minute load average before and after the run.
        "load": [load_before, os.getloadavg()[0]],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nodes", type=int, default=10)
    parser.add_argument("--states", type=int, default=5)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--measure", type=int, help=argparse.SUPPRESS)  # internal: one run, JSON to stdout
    args = parser.parse_args()
    if args.measure is not None:
        print(json.dumps(measure(args.nodes, args.states, args.measure)))
        return
    rows = []
    for workers in args.workers:
        command = [sys.executable, __file__, "--nodes", str(args.nodes), "--states", str(args.states)]
        output = subprocess.run([*command, "--measure", str(workers)], check=True, capture_output=True, text=True)
        rows.append(json.loads(output.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), flush=True)
    first = rows[0]["seconds"]
    print(f"\nring of {args.nodes} nodes, {args.states} states, {rows[0]['candidates']} candidate edges")
    print(f"{'workers':>7} {'seconds':>8} {'speed-up':>8} {'parent MB':>9} {'load':>9}  outcomes")
    for row in rows:
        print(
            f"{row['workers']:>7} {row['seconds']:>8.1f} {first / row['seconds']:>8.2f}"
            f" {row['peak_mb_parent']:>9.0f}"
            f" {row['load'][0]:>4.1f}-{row['load'][1]:<4.1f}  {row['outcomes']}"
        )


if __name__ == "__main__":
    main()
