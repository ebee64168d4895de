"""Large networks: the block-diagonal SDP against the block factor-width-two SDP; prints a table.

    python benchmarks/scalable_benchmark.py                    # rings and random graphs, N = 10, 20, 40, 100
                                                               # (about 40 minutes on 2 busy cores)
    python benchmarks/scalable_benchmark.py --nodes 10 20 --graphs ring --seeds 0 1 2
    python benchmarks/scalable_benchmark.py --fastest          # also bisect on the rate (factor-width path)
    python benchmarks/scalable_benchmark.py --nodes 40 100 --graphs ring --full-max 400 \
        --paths block-diagonal factor-width auto factor-width-min-variance --blas-threads 1

Problems: benchmarks/problems.py, n = 10 states, node i measures modal coordinate i mod n;
"ring" is the ring plus one chord, "random" a random Hamiltonian cycle plus N/2 random edges,
"hard-ring" the 4–5-node rings of hard_ring_problem (one node alone sees a fast unstable mode; --nodes ignored).

Paths (each one SDP, then the independent verification of its gains):
- block-diagonal: dse_engine.synthesis.block_program.BlockProgram, the full LMI as one cone
  (Clarabel's chordal decomposition)
- factor-width: the same BlockProgram with cone "factor_width", the LMI as a sum of 2n×2n PSD pieces
- factor-width-fastest: bisection on the rate λ with the factor-width program (tolerance 0.02)
- auto: dse_engine.design with default options (the ladder by size), as a user or the service runs it
- auto-fastest, auto-min-variance: dse_engine.design with objective fastest / min_variance (noise Σ_w = 0.01 I,
  Σ_i = 0.1), the ladder by size: above N·n_x = 400 the factor-width programs
- factor-width-min-variance: the same min_variance design with lyapunov factor_width at any size

Every measurement runs in a fresh process, with a wall-clock timeout and an address-space
limit, so that its peak memory (max RSS) is its own. Ratios compare runs of one invocation.
On a host with more runnable processes than cores, OpenBLAS's own threads make dense
linear algebra (the verification above all) many times slower: --blas-threads 1 avoids that.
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
NOISE = {"process": 0.01, "measurement": 0.1}
DESIGN_OPTIONS = {  # the paths that call dse_engine.design, and their options
    "auto": {},
    "auto-fastest": {"objective": "fastest"},
    "auto-min-variance": {"objective": "min_variance", "noise": NOISE},
    "factor-width-min-variance": {"objective": "min_variance", "noise": NOISE, "lyapunov": "factor_width"},
}


def measure(spec: dict) -> dict:
    """Run one design described by ``spec`` in this process and report it."""
    sys.path.insert(0, str(HERE))
    from problems import hard_ring_problem, random_problem, ring_problem

    from dse_engine.checks.verification import verify
    from dse_engine.synthesis.block_program import BlockProgram
    from dse_engine.synthesis.factor_width import fastest_factor_width

    if spec["graph"] == "hard-ring":  # its own size: n = 4–5 nodes and as many states
        problem = hard_ring_problem(spec["seed"])
    else:
        maker = ring_problem if spec["graph"] == "ring" else random_problem
        problem = maker(spec["nodes"], spec["states"], seed=spec["seed"])
    row: dict = {"nodes": problem.n_nodes, "stacked_states": problem.n_nodes * problem.n_states}
    row["edges"] = len(problem.edges)
    started = time.perf_counter()
    if spec["path"] in DESIGN_OPTIONS:  # design() itself, everything a result reports included
        from dse_engine import DesignOptions, design

        result = design(problem.with_options(DesignOptions(**DESIGN_OPTIONS[spec["path"]])))
        row["design_seconds"] = row["verify_seconds"] = None  # one call: design, verification and figures
        row["outcome"] = "verified" if result.feasible else result.outcome.value
        row["certified_rate"] = result.certificate.rate_bound if result.certificate else None
        row["spectral_radius"] = result.verification.spectral_radius if result.verification else None
        row["certificate"] = result.certificate.lyapunov if result.certificate else result.start
        row["solves"] = len(result.history)
        if result.certificate and result.certificate.mse_bound is not None:
            row["mse_bound"] = result.certificate.mse_bound
            row["mse"] = sum(result.performance.steady_state_mse.values())
    elif spec["path"] == "factor-width-fastest":
        search = fastest_factor_width(problem, tolerance=0.02)
        row["design_seconds"] = time.perf_counter() - started
        row["certificate"], row["solves"] = "factor_width", len(search.tried)
        row["outcome"] = "verified" if search.best else f"not certified ({search.tried[-1].report.status})"
        if search.best:
            row["certified_rate"] = search.rate
            row["spectral_radius"] = search.best.verification.spectral_radius
        row["verify_seconds"] = None  # inside the bisection, once per usable solve
    else:
        program = BlockProgram(problem, cone="full" if spec["path"] == "block-diagonal" else "factor_width")
        report = program.solve()
        row["design_seconds"] = time.perf_counter() - started
        row["certificate"], row["solves"] = spec["path"].replace("-", "_"), 1
        row["solver_iterations"] = getattr(program._program.solver_stats, "num_iters", None)
        row["compile_seconds"] = program._program.compilation_time
        if report.usable:
            point = program.iterate()
            verify_started = time.perf_counter()
            verification = verify(problem, point.gains)
            row["verify_seconds"] = time.perf_counter() - verify_started
            row["outcome"] = "verified" if verification.passed else "not verified: " + verification.reasons[0]
            row["certified_rate"] = 1.0 if verification.passed else None
            row["spectral_radius"] = verification.spectral_radius
        else:
            row["outcome"] = report.status
    row["seconds"] = time.perf_counter() - started
    row["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def run(spec: dict, timeout: float, memory_gb: float, blas_threads: int | None = None) -> dict:
    limit = int(memory_gb * 2**30)
    env = dict(os.environ)
    if blas_threads:
        env.update(OPENBLAS_NUM_THREADS=str(blas_threads), OMP_NUM_THREADS=str(blas_threads))

    def cap_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    try:
        completed = subprocess.run(
            [sys.executable, __file__, "--one", json.dumps(spec)],
            capture_output=True,
            text=True,
            check=False,
            timeout=timeout,
            preexec_fn=cap_memory,
            env=env,
        )
    except subprocess.TimeoutExpired:
        return {"outcome": f"timeout > {timeout:.0f} s"}
    if completed.returncode != 0:
        lines = completed.stderr.strip().splitlines() or [f"exit code {completed.returncode}"]
        return {"outcome": "crashed: " + lines[-1][:80]}
    return json.loads(completed.stdout.strip().splitlines()[-1])


def cell(value, fmt: str) -> str:
    return "" if value is None else format(value, fmt)


HEADER = (
    "| graph | N | N·n_x | edges | path | outcome | certificate | solves | IPM iterations | design s (compile) |"
    " verify s | total s | peak MB |"
    " certified rate | ρ(S) | MSE bound / exact | speed-up |\n" + "|---" * 17 + "|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", type=int, nargs="+", default=[10, 20, 40, 100])
    parser.add_argument("--states", type=int, default=10)
    parser.add_argument("--graphs", nargs="+", default=["ring", "random"], choices=["ring", "random", "hard-ring"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--paths", nargs="+", default=["block-diagonal", "factor-width"])
    parser.add_argument("--fastest", action="store_true", help="also run factor-width-fastest")
    parser.add_argument("--full-max", type=int, default=400, help="largest N·n_x for the block-diagonal path")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per measurement")
    parser.add_argument("--memory-gb", type=float, default=8.0, help="address-space limit per measurement")
    parser.add_argument(
        "--blas-threads", type=int, help="OPENBLAS_NUM_THREADS of each measurement (1 helps on an oversubscribed host)"
    )
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(json.loads(args.one))))
        return

    paths = args.paths + (["factor-width-fastest"] if args.fastest else [])
    print(HEADER, flush=True)
    for graph in args.graphs:
        for nodes in args.nodes:
            for seed in args.seeds:
                full_seconds = None
                for path in paths:
                    spec = {"graph": graph, "nodes": nodes, "states": args.states, "seed": seed, "path": path}
                    if path == "block-diagonal" and nodes * args.states > args.full_max:
                        row = {"outcome": f"not run (N·n_x > {args.full_max})"}
                    else:
                        row = run(spec, args.timeout, args.memory_gb, args.blas_threads)
                    if path == "block-diagonal":
                        full_seconds = row.get("seconds")
                    speed_up = full_seconds / row["seconds"] if full_seconds and row.get("seconds") else None
                    label = graph if len(args.seeds) == 1 else f"{graph} (seed {seed})"
                    mse = f"{row['mse_bound']:.4g} / {row['mse']:.4g}" if "mse" in row else ""
                    compile_s = f" ({row['compile_seconds']:.1f})" if row.get("compile_seconds") else ""
                    print(
                        f"| {label} | {row.get('nodes', nodes)} | {row.get('stacked_states', nodes * args.states)} |"
                        f" {row.get('edges', '')} | {path} |"
                        f" {row['outcome']} | {row.get('certificate', '')} | {row.get('solves', '')} |"
                        f" {row.get('solver_iterations') or ''} | {cell(row.get('design_seconds'), '.1f')}{compile_s} |"
                        f" {cell(row.get('verify_seconds'), '.2f')} | {cell(row.get('seconds'), '.1f')} |"
                        f" {cell(row.get('peak_mb'), '.0f')} | {cell(row.get('certified_rate'), '.3f')} |"
                        f" {cell(row.get('spectral_radius'), '.4f')} | {mse} | {cell(speed_up, '.1f')} |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
