"""Cost of the loss figures: loss_margin and loss_floor on the paper's cases and on rings up to N·n_x = 400.

    .venv/bin/python benchmarks/loss_benchmark.py [--sizes 10x5,20x10,40x10]

Each problem is designed with default options first (not timed); then loss_margin
(dse_engine.checks.loss) is timed with the number of spectral radii of the
second-moment map it needed. performance() skips the margin above MAX_LOSS_STATES.
"""

from __future__ import annotations

import argparse
import time

from problems import ring_problem

from dse_engine import design
from dse_engine.checks.loss import MAX_LOSS_STATES, loss_floor, loss_margin
from dse_engine.examples import paper_problem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10x5,20x10,40x10", help="rings as <nodes>x<states>, comma-separated")
    arguments = parser.parse_args()
    cases = [(f"paper {case}", paper_problem(case)) for case in ("gb", "ga", "ga_c4prime")]
    for size in arguments.sizes.split(","):
        nodes, states = (int(v) for v in size.split("x"))
        cases.append((f"ring_problem({nodes}, {states})", ring_problem(nodes, states)))
    print(f"performance() computes loss_margin up to N·n_x = {MAX_LOSS_STATES}")
    header = ("problem", "N·n_x", "design s", "loss_margin", "loss_floor", "ρ(T) evals", "margin s")
    print(f"{header[0]:<24} " + " ".join(f"{h:>12}" for h in header[1:]))
    for name, problem in cases:
        start = time.perf_counter()
        gains = design(problem).numeric_gains(problem)
        designed = time.perf_counter() - start
        start = time.perf_counter()
        margin = loss_margin(problem, gains)
        elapsed = time.perf_counter() - start
        value = "null" if margin.value is None else f"{margin.value:.6g}"
        print(
            f"{name:<24} {problem.stacked_states:>12} {designed:>12.2f} {value:>12} {loss_floor(problem):>12.4g}"
            f" {margin.evaluations:>12} {elapsed:>12.2f}",
            flush=True,
        )
        if margin.note:
            print(f"  note: {margin.note}")


if __name__ == "__main__":
    main()
