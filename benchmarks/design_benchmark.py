"""Time the design of the paper's cases and of growing problems; print tables.

    python benchmarks/design_benchmark.py            # everything (about 20 minutes on 2 cores)
    python benchmarks/design_benchmark.py --quick    # no reference, no faithful runs, small sizes

Every measurement runs in a fresh process so that its peak memory (max RSS) is
its own. Ratios compare runs made by the same invocation on the same machine.

Implementations:
- reference: the plain Algorithm 1 of reference_ccl.py (cvxpy rebuilt each iteration, Clarabel defaults)
- project: dse_engine.design with default options (full Q, block-diagonal start)
- project-lmi: dse_engine.design with start = "lmi", the paper's own start
- block-diagonal: dse_engine.design with lyapunov = "block_diagonal"
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def measure(spec: dict) -> dict:
    """Run one design described by ``spec`` in this process and report it."""
    sys.path.insert(0, str(HERE))
    from problems import ring_problem
    from reference_ccl import reference_design

    from dse_engine import DesignOptions, design, paper_problem

    settings = {
        "reference": {"start": "lmi"},
        "project": {},
        "project-lmi": {"start": "lmi"},
        "block-diagonal": {"lyapunov": "block_diagonal"},
    }[spec["impl"]]
    options = DesignOptions(**settings, max_iterations=spec.get("max_iterations", 100))
    if spec["kind"] == "paper":
        problem = paper_problem(spec["case"]).with_options(options)
    else:
        problem = ring_problem(spec["nodes"], spec["states"], options=options)
    started = time.perf_counter()
    if spec["impl"] == "reference":
        row = reference_design(problem, max_iterations=options.max_iterations)
    else:
        result = design(problem)
        row = {
            "outcome": result.outcome.value,
            "iterations": result.iterations,
            "solve_seconds": [r.seconds for r in result.history],
            "spectral_radius": result.verification.spectral_radius if result.verification else None,
        }
    row["seconds"] = time.perf_counter() - started
    row["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    row["stacked_states"] = problem.n_nodes * problem.n_states
    return row


def run(spec: dict) -> dict:
    completed = subprocess.run(
        [sys.executable, __file__, "--one", json.dumps(spec)], capture_output=True, text=True, check=False
    )
    if completed.returncode != 0:
        return {"outcome": "crashed: " + completed.stderr.strip().splitlines()[-1], "solve_seconds": []}
    return json.loads(completed.stdout.strip().splitlines()[-1])


def describe(spec: dict, row: dict) -> str:
    solves = row.get("solve_seconds", [])
    per_solve = sum(solves) / len(solves) if solves else float("nan")
    rho = row.get("spectral_radius")
    label = spec["case"] if spec["kind"] == "paper" else f"ring N={spec['nodes']} n={spec['states']}"
    return (
        f"| {label} | {row.get('stacked_states', '')} | {spec['impl']} | {row['outcome']} |"
        f" {row.get('iterations', '')} | {per_solve:.3f} | {row.get('seconds', float('nan')):.2f} |"
        f" {row.get('peak_mb', float('nan')):.0f} | {'' if rho is None else f'{rho:.6f}'} |"
    )


HEADER = (
    "| problem | N·n_x | implementation | outcome | iterations | s per SDP | total s | peak MB | ρ(S) |\n"
    "|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="skip the reference and the large sizes")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(json.loads(args.one))))
        return

    print("## The paper's cases\n")
    print(
        HEADER.replace("| peak MB | ρ(S) |", "| peak MB | ρ(S) | speed-up vs reference |").replace(
            "|---|---|---|---|---|---|---|---|---|", "|---|---|---|---|---|---|---|---|---|---|"
        )
    )
    implementations = ["project", "block-diagonal"] if args.quick else ["reference", "project", "project-lmi"]
    for case in ["gb", "ga_c4prime", "ga"]:
        reference_seconds = None
        for impl in implementations:
            spec = {"kind": "paper", "case": case, "impl": impl}
            row = run(spec)
            if impl == "reference":
                reference_seconds = row.get("seconds")
            ratio = f"{reference_seconds / row['seconds']:.1f}×" if reference_seconds and row.get("seconds") else ""
            print(describe(spec, row) + f" {ratio} |", flush=True)

    print("\n## Growing problems (ring of N nodes plus one chord, n states)\n")
    print(HEADER)
    # Full Q: three CCL iterations from the paper's start give the per-SDP cost.
    full_sizes = [(5, 2), (5, 4), (5, 5), (6, 5)] if args.quick else [(5, 2), (5, 4), (5, 5), (6, 5), (8, 5)]
    for nodes, states in full_sizes:
        spec = {"kind": "ring", "nodes": nodes, "states": states, "impl": "project-lmi", "max_iterations": 3}
        print(describe(spec, run(spec)), flush=True)
    block_sizes = (
        [(5, 2), (5, 5), (10, 5), (20, 5)]
        if args.quick
        else [(5, 2), (5, 5), (10, 5), (20, 5), (10, 10), (30, 5), (40, 5)]
    )
    for nodes, states in block_sizes:
        spec = {"kind": "ring", "nodes": nodes, "states": states, "impl": "block-diagonal"}
        print(describe(spec, run(spec)), flush=True)
    for nodes, states in [(5, 2), (5, 5), (8, 5)]:
        spec = {"kind": "ring", "nodes": nodes, "states": states, "impl": "project"}
        print(describe(spec, run(spec)), flush=True)


if __name__ == "__main__":
    main()
