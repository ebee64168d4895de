"""Peak memory and wall time of each program of the design ladder, measured, against dse_engine.synthesis.footprint.

    OPENBLAS_NUM_THREADS=1 python benchmarks/footprint_benchmark.py            # every program, about 12 minutes
    OPENBLAS_NUM_THREADS=1 python benchmarks/footprint_benchmark.py --programs block_diagonal min_variance
    OPENBLAS_NUM_THREADS=1 python benchmarks/footprint_benchmark.py --fit       # also fit the constants anew

Each measurement runs one program once in a fresh process (an address-space limit, ``--memory-gb``, and a
timeout), which reports its own peak RSS (``ru_maxrss``) and the program's wall time; the problem is built
before the clock starts. The SDPs are solved as the ladder's rungs solve them (Clarabel, its defaults);
the descent runs a fixed number of BFGS evaluations and its time is reported per evaluation; the verification
is :func:`dse_engine.checks.verification.verify_gains` of zero gains on a stable plant (S = ½I, the Stein
solve and the eigenvalues at full size).

Families (benchmarks/big_plants.py, benchmarks/problems.py):
- ``relative``: relative_ring(agents): N = agents, n_x = 2·agents, 4–6 outputs a node, 2N edges;
- ``ring``: ring_problem(N, 10): a ring plus one chord, n_x = 10, one output a node;
- ``stable``: relative_ring's sensing and graph with A = ½I (zero gains are stable: the descent, the
  polish and the verification start there).

``--fit`` fits memory = base + slope·metric by least squares on each model's rows (the metric of
:func:`dse_engine.synthesis.footprint.sizes`) and time = scale·metric^power in log space, prints the
constants to paste into dse_engine/synthesis/footprint.py, and writes everything to
benchmarks/results/footprint.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "footprint.json"
NOISE = {"process": 1.0, "measurement": 1.0}
DESCENT_EVALUATIONS = 40  # the descent's measured budget (its time is reported per evaluation)

# (program, family, size): size is agents for relative/stable, nodes for ring.
PLAN = {
    "block_diagonal": [
        ("relative", 3),
        ("relative", 4),
        ("relative", 5),
        ("relative", 6),
        ("ring", 10),
        ("ring", 20),
        ("ring", 30),
    ],
    "rate_descent": [("relative", 3), ("relative", 4), ("relative", 5)],
    "min_variance": [("relative", 3), ("relative", 4), ("relative", 5), ("relative", 6), ("ring", 10)],
    "factor_width": [("relative", 4), ("relative", 6), ("relative", 8), ("ring", 20), ("ring", 40)],
    "factor_width_min_variance": [("relative", 4), ("relative", 6), ("relative", 8), ("ring", 40)],
    "lmi_start": [("relative", 3), ("ring", 2), ("ring", 3), ("ring", 4)],
    "verification": [("stable", 6), ("stable", 10), ("stable", 14), ("stable", 18), ("stable", 24)],
    "min_variance_descent": [("stable", 3), ("stable", 5), ("stable", 7), ("stable", 9)],
    "polish": [("stable", 3), ("stable", 5), ("stable", 7)],
}


def build(family: str, size: int, objective: str):
    sys.path.insert(0, str(HERE))
    import numpy as np
    from big_plants import _build, _relative_measurements, relative_ring
    from problems import ring_problem

    from dse_engine import DesignOptions

    options = DesignOptions(objective=objective, noise=NOISE)
    if family == "relative":
        return relative_ring(size, options)
    if family == "ring":
        return ring_problem(size, 10, options=options)
    neighbours = [[(i - 1) % size, (i + 1) % size] for i in range(size)]
    return _build(0.5 * np.eye(2 * size), _relative_measurements(size, neighbours), neighbours, options)


def measure(spec: dict) -> dict:
    """Run one program on one problem in this process and report its peak RSS and wall time."""
    import numpy as np

    from dse_engine.model.gains import Gains

    program = spec["program"]
    objective = "min_variance" if "variance" in program else "feasible"
    problem = build(spec["family"], spec["size"], objective)
    row = {**spec, "nodes": problem.n_nodes, "states": problem.n_states, "edges": len(problem.edges)}
    row["before_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    zero = Gains(
        W=np.eye(problem.n_nodes),
        L=tuple(np.zeros((problem.n_states, c.shape[0])) for c in problem.C),
        M=tuple(np.zeros((problem.n_states, problem.n_states)) for _ in problem.edges),
    )
    started = time.perf_counter()
    if program in ("block_diagonal", "min_variance", "rate_descent", "factor_width", "factor_width_min_variance"):
        from dse_engine.synthesis.block_program import BlockProgram

        goal = {"rate_descent": "margin", "block_diagonal": "feasible", "factor_width": "feasible"}.get(
            program, "min_variance"
        )
        cone = "factor_width" if program.startswith("factor_width") else "full"
        sdp = BlockProgram(problem, goal, cone=cone, plant_scaled=program in ("min_variance", "rate_descent"))
        row["status"] = sdp.solve().status
    elif program == "lmi_start":
        from dse_engine.synthesis.ccl import CCLProgram

        row["status"] = CCLProgram(problem).solve_start().status
    elif program == "verification":
        from dse_engine.checks.verification import verify_gains

        row["status"] = "passed" if verify_gains(problem, zero).passed else "failed"
    elif program == "min_variance_descent":
        from dse_engine.synthesis.variance_descent import minimise_mse

        found = minimise_mse(problem, zero, iterations=DESCENT_EVALUATIONS, evaluations=DESCENT_EVALUATIONS)
        row["status"] = found.report.reason
        row["evaluations"] = found.report.evaluations
    elif program == "polish":
        from dse_engine.synthesis import polish

        calls = []
        gradient = polish._RadiusSearch.radius_and_gradient

        def counted(self, theta):
            calls.append(1)
            return gradient(self, theta)

        polish._RadiusSearch.radius_and_gradient = counted
        polish.polish(problem, zero, rounds=1, iterations_per_round=10)
        row["status"], row["evaluations"] = "done", len(calls)
    else:
        raise ValueError(program)
    row["seconds"] = time.perf_counter() - started
    row["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return row


def run(spec: dict, timeout: float, memory_gb: float) -> dict:
    limit = int(memory_gb * 2**30)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}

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
        return {**spec, "status": f"timeout > {timeout:.0f} s"}
    if completed.returncode != 0:
        lines = completed.stderr.strip().splitlines() or [f"exit code {completed.returncode}"]
        return {**spec, "status": "crashed: " + lines[-1][:80]}
    return json.loads(completed.stdout.strip().splitlines()[-1])


def with_estimate(row: dict) -> dict:
    """The row with the compiled sizes and the estimate of dse_engine.synthesis.footprint."""
    from dse_engine.synthesis import footprint

    problem = build(row["family"], row["size"], "min_variance")
    program = row["program"]
    size = footprint.sizes(problem, program)
    # the model of one solve (one evaluation of a search), times the evaluations this run made
    estimate = footprint._model(footprint.MODEL_OF[program], size.metric)
    seconds = estimate.seconds * row.get("evaluations", 1)
    return {
        **row,
        "stacked_states": problem.stacked_states,
        "variables": size.variables,
        "cones": list(size.cone_sides),
        "metric": size.metric,
        "estimated_mb": estimate.memory_mb,
        "estimated_seconds": seconds,
    }


def _ahead(row: dict) -> bool:
    """Whether the model describes code not written yet at this size: the MSE descent above
    footprint.DENSE_METRIC_UP_TO gains, which is to switch to L-BFGS, still keeps a dense BFGS matrix today."""
    from dse_engine.synthesis.footprint import DENSE_METRIC_UP_TO

    return row["program"] == "min_variance_descent" and row["variables"] > DENSE_METRIC_UP_TO


def _line(x: list[float], y: list[float]) -> tuple[float, float]:
    """The least-squares slope and intercept of y on x."""
    mean_x, mean_y = sum(x) / len(x), sum(y) / len(y)
    slope = sum((a - mean_x) * (b - mean_y) for a, b in zip(x, y, strict=True)) / sum((a - mean_x) ** 2 for a in x)
    return slope, mean_y - slope * mean_x


def fit(rows: list[dict]) -> dict[str, dict[str, float]]:
    """memory = base + slope·metric (least squares) and seconds = scale·metric^power (log space), by model."""
    from dse_engine.synthesis.footprint import MODEL_OF

    constants = {}
    for model in sorted({MODEL_OF[row["program"]] for row in rows}):
        mine = [r for r in rows if MODEL_OF[r["program"]] == model and "peak_mb" in r and not _ahead(r)]
        if len(mine) < 2:
            continue
        x = [r["metric"] for r in mine]
        memory = [r["peak_mb"] for r in mine]
        seconds = [r["seconds"] / r.get("evaluations", 1) for r in mine]
        slope, _ = _line(x, memory)
        slope = max(slope, 0.0)
        base = max(sum(memory) / len(memory) - slope * sum(x) / len(x), 0.0)
        power, log_scale = _line([math.log(a) for a in x], [math.log(max(s, 1e-4)) for s in seconds])
        constants[model] = {
            "base_mb": base,
            "mb_per_metric": slope,
            "seconds_scale": math.exp(log_scale),
            "seconds_power": power,
        }
    return constants


def table(rows: list[dict]) -> str:
    lines = [
        "| program | family | size | N | n_x | N·n_x | metric | status | peak MB | estimate MB | seconds"
        " | estimate s |",
        "|---" * 12 + "|",
    ]
    for r in rows:
        if "peak_mb" not in r:
            lines.append(f"| {r['program']} | {r['family']} | {r['size']} |  |  |  |  | {r['status']} |  |  |  |  |")
            continue
        lines.append(
            f"| {r['program']} | {r['family']} | {r['size']} | {r['nodes']} | {r['states']} | {r['stacked_states']}"
            f" | {r['metric']:.3g} | {r['status']} | {r['peak_mb']:.0f} | {r['estimated_mb']:.0f}"
            f" | {r['seconds']:.2f} | {r['estimated_seconds']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--programs", nargs="+", default=list(PLAN), choices=list(PLAN))
    parser.add_argument("--timeout", type=float, default=150.0, help="seconds per measurement")
    parser.add_argument("--memory-gb", type=float, default=6.0, help="address-space limit per measurement")
    parser.add_argument("--fit", action="store_true", help="fit the model's constants to these measurements")
    parser.add_argument(
        "--refit", action="store_true", help="measure nothing: the estimates and the fit of the recorded measurements"
    )
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(json.loads(args.one))))
        return
    if args.refit:
        recorded = json.loads(RESULTS.read_text(encoding="utf-8"))
        rows = [with_estimate(row) if "peak_mb" in row else row for row in recorded["rows"]]
        constants = fit(rows)
        print(table(rows))
        print(json.dumps(constants, indent=2))
        document = {**recorded, "rows": rows, "fitted": constants}
        RESULTS.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
        return
    rows = []
    for program in args.programs:
        for family, size in PLAN[program]:
            row = run({"program": program, "family": family, "size": size}, args.timeout, args.memory_gb)
            rows.append(with_estimate(row) if "peak_mb" in row else row)
            print(json.dumps(rows[-1]), flush=True)
    constants = fit(rows) if args.fit else None
    print(table(rows))
    if constants:
        print(json.dumps(constants, indent=2))
    RESULTS.parent.mkdir(exist_ok=True)
    command = "OPENBLAS_NUM_THREADS=1 python benchmarks/footprint_benchmark.py " + " ".join(sys.argv[1:])
    document = {"command": command.strip(), "rows": rows, "fitted": constants}
    RESULTS.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
