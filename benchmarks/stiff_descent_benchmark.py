"""min_variance on stiff plants (issue 31) and the paper's cases: exact MSE, ρ(S), the MSE/floor ratio before and
after the descent on the exact MSE, its iterations and why it stopped, and the time.

    OPENBLAS_NUM_THREADS=1 python benchmarks/stiff_descent_benchmark.py

"before" is the exact MSE of the design the descent starts from (the min-variance SDP's or the robust start's),
"after" the design's own figure.
"""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from problems import STIFF_PROBLEMS

from dse_engine import DesignOptions, design, paper_problem
from dse_engine.checks.information_floor import information_floor_mse

OPTIONS = DesignOptions(objective="min_variance", noise={"process": 0.01, "measurement": 0.1})


def cases():
    for name, build in STIFF_PROBLEMS.items():
        yield name, build(OPTIONS)
    for case in ("ga", "gb", "ga_c4prime"):
        yield case, paper_problem(case).with_options(OPTIONS)


def main() -> None:
    print(
        "| plant | N·n_x | outcome | exact MSE | floor | before/floor | after/floor | ρ(S) | iterations | stopped | s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, problem in cases():
        started = time.perf_counter()
        result = design(problem)
        seconds = time.perf_counter() - started
        floor = sum(information_floor_mse(problem).values())
        mse = sum(result.performance.steady_state_mse.values()) if result.performance else float("nan")
        rows = [row for row in result.history if row.program == "min_variance_descent"]
        note = rows[-1].note if rows else ""
        found = re.search(r"(\d+) iterations .* exact MSE ([\d.e+-]+) → ([\d.e+-]+).*stopped because ([^;]+)", note)
        before = float(found.group(2)) / floor if found else float("nan")
        iterations, why = (found.group(1), found.group(4)) if found else ("–", "no descent")
        radius = result.performance.spectral_radius if result.performance else float("nan")
        print(
            f"| {name} | {problem.stacked_states} | {result.outcome.value} | {mse:.10g} | {floor:.10g} |"
            f" {before:.6f} | {mse / floor:.6f} | {radius:.6f} | {iterations} | {why} | {seconds:.1f} |"
        )


if __name__ == "__main__":
    main()
