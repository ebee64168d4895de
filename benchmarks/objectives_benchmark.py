"""Design objectives compared: certified λ, ρ(S), exact MSE, seconds and peak memory per case and design.

    python benchmarks/objectives_benchmark.py            # everything (about half an hour on 2 cores)
    python benchmarks/objectives_benchmark.py --quick    # paper cases and 8 hard rings only

Designs: default (objective feasible), fastest, min_variance, and the paper's
Algorithm 1 (lyapunov full, start lmi, at most 30 CCL iterations; only where
N·n_x ≤ 40). Every run uses the same noise (Σ_w = 0.01 I, Σ_i = 0.1 I) so that
each reports the exact steady-state MSE Σ_i E‖e_i‖² of its gains; every figure
comes from the returned gains and Lyapunov matrix (certificate and performance),
each measurement in a fresh process so that its peak memory (max RSS) is its own.
The hard-ring family (benchmarks/problems.py: hard_ring_problem) reports the
solved fraction per design.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
NOISE = {"process": 0.01, "measurement": 0.1}
DESIGNS = {
    "default": {},
    "fastest": {"objective": "fastest"},
    "min_variance": {"objective": "min_variance"},
    "algorithm_1": {"lyapunov": "full", "start": "lmi", "max_iterations": 30},
}


def build(spec: dict):
    sys.path.insert(0, str(HERE))
    from problems import hard_ring_problem, ring_problem

    from dse_engine import DesignOptions, paper_problem

    options = DesignOptions(noise=NOISE, **DESIGNS[spec["design"]])
    if spec["kind"] == "paper":
        return paper_problem(spec["case"]).with_options(options)
    if spec["kind"] == "hard_ring":
        return hard_ring_problem(spec["seed"], options=options)
    return ring_problem(spec["nodes"], spec["states"], options=options)


def measure(spec: dict) -> dict:
    """Run one design in this process and report it."""
    from dse_engine import design

    problem = build(spec)
    started = time.perf_counter()
    result = design(problem)
    seconds = time.perf_counter() - started
    certificate = getattr(result, "certificate", None) if result.feasible else None
    performance = getattr(result, "performance", None) if result.feasible else None
    mse = performance.steady_state_mse if performance is not None else None
    return {
        "outcome": result.outcome.value,
        "stacked_states": problem.n_nodes * problem.n_states,
        "rate_bound": certificate.rate_bound if certificate else None,
        "mse_bound": certificate.mse_bound if certificate else None,
        "lyapunov": certificate.lyapunov if certificate else None,
        "spectral_radius": performance.spectral_radius if performance else None,
        "settling_steps": performance.settling_steps if performance else None,
        "mse": sum(mse.values()) if mse else None,
        "kalman_mse": sum(performance.centralized_kalman_mse.values())
        if performance and performance.centralized_kalman_mse
        else None,
        "rows": len(result.history),
        "seconds": seconds,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def run(spec: dict) -> dict:
    completed = subprocess.run(
        [sys.executable, __file__, "--one", json.dumps(spec)], capture_output=True, text=True, check=False
    )
    if completed.returncode != 0:
        lines = completed.stderr.strip().splitlines() or ["no output"]
        return {"outcome": "crashed: " + lines[-1]}
    return json.loads(completed.stdout.strip().splitlines()[-1])


def number(value, digits: int = 4) -> str:
    return "" if value is None else f"{value:.{digits}g}"


HEADER = (
    "| case | N·n_x | design | outcome | certified λ | ρ(S) | exact MSE | MSE bound | settling | rows | s | peak MB |\n"
    "|---|---|---|---|---|---|---|---|---|---|---|---|"
)


def describe(label: str, design: str, row: dict) -> str:
    return (
        f"| {label} | {row.get('stacked_states', '')} | {design} | {row['outcome']} |"
        f" {number(row.get('rate_bound'))} | {number(row.get('spectral_radius'))} | {number(row.get('mse'))} |"
        f" {number(row.get('mse_bound'))} | {row.get('settling_steps', '')} | {row.get('rows', '')} |"
        f" {number(row.get('seconds'), 3)} | {number(row.get('peak_mb'), 4)} |"
    )


def table(cases: list[tuple[str, dict]], designs: list[str]) -> None:
    print(HEADER)
    for label, spec in cases:
        for design in designs:
            if design == "algorithm_1" and spec.get("stacked", 0) > 40:
                continue
            print(describe(label, design, run({**spec, "design": design})), flush=True)


def hard_rings(seeds: range, designs: list[str]) -> None:
    print("| design | solved | median certified λ | median ρ(S) | median s | max s | max peak MB |")
    print("|---|---|---|---|---|---|---|")
    for design in designs:
        rows = [run({"kind": "hard_ring", "seed": seed, "design": design}) for seed in seeds]
        solved = [r for r in rows if r["outcome"] == "feasible"]
        failed = [seed for seed, r in zip(seeds, rows, strict=True) if r["outcome"] != "feasible"]

        def median(key: str, group: list[dict]) -> str:
            values = [r[key] for r in group if r.get(key) is not None]
            return number(statistics.median(values)) if values else ""

        print(
            f"| {design} | {len(solved)}/{len(rows)}{f' (failed seeds {failed})' if failed else ''} |"
            f" {median('rate_bound', solved)} | {median('spectral_radius', solved)} | {median('seconds', rows)} |"
            f" {number(max((r.get('seconds', 0) for r in rows), default=None), 3)} |"
            f" {number(max((r.get('peak_mb', 0) for r in rows), default=None), 4)} |",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="paper cases and 8 hard rings only")
    parser.add_argument("--only", choices=["paper", "hard_rings", "rings"], help="one section only")
    parser.add_argument("--designs", nargs="+", choices=list(DESIGNS), default=list(DESIGNS), help="a subset")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(json.loads(args.one))))
        return
    designs = args.designs
    if args.only in (None, "paper"):
        print("## The paper's cases\n")
        paper = [(case, {"kind": "paper", "case": case, "stacked": 25}) for case in ("gb", "ga_c4prime", "ga")]
        table(paper, designs)
    if args.only in (None, "hard_rings"):
        print("\n## Hard rings: one node alone sees a fast unstable mode (6 ≤ |λ| ≤ 12)\n")
        hard_rings(range(8 if args.quick else 24), [d for d in designs if d != "algorithm_1"])
    if args.quick or args.only not in (None, "rings"):
        return
    print("\n## Larger rings (ring plus one chord, benchmarks/problems.py: ring_problem)\n")
    sizes = [(10, 10), (20, 5), (40, 5), (80, 5)]
    rings = [(f"ring N={N} n={n}", {"kind": "ring", "nodes": N, "states": n, "stacked": N * n}) for N, n in sizes]
    table(rings, [d for d in designs if d != "algorithm_1"])


if __name__ == "__main__":
    main()
