"""Plants with tens of states per node: time, peak memory and exact MSE / information floor of each design.

    python benchmarks/big_plants_benchmark.py                 # the table of docs/guide/large-networks.md
    python benchmarks/big_plants_benchmark.py --stretch       # adds the 40-agent ring (N·n_x = 3200)
    python benchmarks/big_plants_benchmark.py --only ring-10  # one case

Each design runs in a fresh process (the peak resident memory is that process's own ru_maxrss) under an address-space
limit (``--cap-mb``, so that a program that does not fit fails alone with MemoryError instead of taking the
machine) and the design's memory budget (``--budget-mb``, DesignLimits.memory_budget_mb). Families
(benchmarks/big_plants.py): relative-measurement rings and chains (A = I, 2 states per agent, every node
estimating every position) and chains of lightly damped coupled oscillators; process and measurement noise I.
The figures per history row: its program, seconds and, where the row's objective is an exact MSE (the fixed point
and the descent), that MSE over the information floor.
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

# name: (family, arguments); N·n_x in the comment
CASES = {
    "ring-10": ("relative_ring", (10,)),  # 200, n_x 20
    "chain-10": ("relative_chain", (10,)),  # 200
    "oscillators-10x10": ("coupled_chain", (10, 10)),  # 200
    "ring-20": ("relative_ring", (20,)),  # 800, n_x 40
    "chain-20": ("relative_chain", (20,)),  # 800
    "oscillators-20x20": ("coupled_chain", (20, 20)),  # 800
}
STRETCH = {"ring-40": ("relative_ring", (40,))}  # 3200, n_x 80
OBJECTIVES = ("min_variance", "feasible")
EXACT_MSE_ROWS = {"blue_start", "min_variance_descent"}


def run_one(family: str, arguments: list[int], objective: str, budget_mb: int) -> dict:
    """One design in this process: its figures as a dict."""
    sys.path.insert(0, str(HERE))
    import big_plants
    import numpy as np

    from dse_engine import DesignLimits, design
    from dse_engine.checks.information_floor import information_floor_mse
    from dse_engine.checks.verification import error_dynamics
    from dse_engine.model.gains import Gains

    noisy = getattr(big_plants, family)(*arguments)  # process and measurement noise I
    update = {"objective": objective} if objective == "min_variance" else {"noise": None}
    problem = noisy.with_options(noisy.options.model_copy(update=update))
    started = time.perf_counter()
    try:
        result = design(problem, limits=DesignLimits(memory_budget_mb=budget_mb))
    except MemoryError:
        return {"outcome": "MemoryError", "seconds": time.perf_counter() - started}
    seconds = time.perf_counter() - started
    figures = {"outcome": result.outcome, "seconds": seconds, "stacked_states": problem.stacked_states}
    floor = None
    if result.gains is not None:
        # the exact MSE of the returned gains under the family's noise (the default design is made without it)
        floor_started = time.perf_counter()
        floor = sum(information_floor_mse(noisy).values())
        figures["floor_seconds"] = time.perf_counter() - floor_started
        covariance = error_dynamics(noisy, Gains.from_document(result.gains, problem)).covariance()
        figures["mse"] = mse = float(np.trace(covariance)) if covariance is not None else None
        if floor and mse is not None:
            figures["mse_over_floor"] = mse / floor
        figures["spectral_radius"] = result.verification.spectral_radius
    rows = []
    for row in result.history:
        entry = {"program": row.program, "status": row.solver_status, "seconds": row.seconds}
        # with noise (min_variance) the fixed point's and the descent's objective is the exact MSE
        if objective == "min_variance" and row.program in EXACT_MSE_ROWS and row.objective is not None and floor:
            entry["mse_over_floor"] = row.objective / floor
        rows.append(entry)
    figures["rows"] = rows
    if result.outcome != "feasible":
        figures["message"] = result.message
    return figures


def measure(name: str, family: str, arguments: tuple[int, ...], objective: str, cap_mb: int, budget_mb: int) -> dict:
    """Run one case in a fresh process under the address-space cap; its figures and peak memory."""
    command = [sys.executable, __file__, "--child", family, ",".join(map(str, arguments)), objective, str(budget_mb)]

    def cap() -> None:
        limit = cap_mb * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    finished = subprocess.run(command, capture_output=True, text=True, preexec_fn=cap, env=os.environ.copy())
    if finished.returncode != 0:
        figures = {"outcome": f"exit {finished.returncode}", "stderr": finished.stderr[-400:]}
    else:
        figures = json.loads(finished.stdout.strip().splitlines()[-1])
    figures.update(case=name, objective=objective)
    return figures


def table(results: list[dict]) -> str:
    lines = [
        "| case | N·n_x | objective | outcome | seconds | peak MB | MSE / floor | rows (seconds, MSE / floor) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        rows = ", ".join(
            f"{row['program']} {row['seconds']:.1f}"
            + (f" ({row['mse_over_floor']:.4f})" if "mse_over_floor" in row else "")
            + ("" if row["status"] in ("certified", "optimal") else f" [{row['status']}]")
            for row in r.get("rows", [])
        )
        ratio = f"{r['mse_over_floor']:.4f}" if "mse_over_floor" in r else "–"
        peak = f"{r['peak_mb']:.0f}" if r.get("peak_mb") else "–"
        seconds = f"{r['seconds']:.1f}" if "seconds" in r else "–"
        lines.append(
            f"| {r['case']} | {r.get('stacked_states', '–')} | {r['objective']} | {r['outcome']} | {seconds} | {peak}"
            f" | {ratio} | {rows} |"
        )
    return "\n".join(lines)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        family, arguments, objective, budget = sys.argv[2:6]
        figures = run_one(family, [int(a) for a in arguments.split(",")], objective, int(budget))
        figures["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # this process's peak
        print(json.dumps(figures))
        return
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stretch", action="store_true", help="add the 40-agent ring (N·n_x = 3200)")
    parser.add_argument("--only", action="append", help="run only these cases (repeatable)")
    parser.add_argument("--objective", choices=OBJECTIVES, action="append")
    parser.add_argument("--cap-mb", type=int, default=8000, help="address-space limit of each design's process")
    parser.add_argument("--budget-mb", type=int, default=4000, help="the design's memory budget (DesignLimits)")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    options = parser.parse_args()
    cases = {**CASES, **(STRETCH if options.stretch else {})}
    if options.only:
        cases = {name: cases[name] for name in options.only}
    results = []
    for name, (family, arguments) in cases.items():
        for objective in options.objective or OBJECTIVES:
            figures = measure(name, family, arguments, objective, options.cap_mb, options.budget_mb)
            results.append(figures)
            print(json.dumps(figures), file=sys.stderr, flush=True)
    print(table(results))
    if options.json:
        options.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
