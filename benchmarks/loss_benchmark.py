"""Cost of the loss figures on the paper's cases and on rings up to N·n_x = 400.

    OPENBLAS_CORETYPE=Haswell OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/loss_benchmark.py \
        [--sizes 10x5,20x10,30x10,40x10]

Each problem is designed with default options first (timed; the default design computes no
margin); then loss_margin (dse_engine.checks.loss) is timed with the number
of spectral radii of the second-moment map it needed, and, at half the margin with
noise, the two figures options.link_loss adds to every result at every size:
mean_square_spectral_radius (one ρ(T_p)) and lossy_steady_state_mse (one stationary
second moment). performance() computes the margin, when asked for (options.loss_margin or
options.link_loss), up to MAX_LOSS_STATES.
"""

from __future__ import annotations

import argparse
import time

from problems import ring_problem

from dse_engine import design
from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.loss import MAX_LOSS_STATES, loss_floor, loss_margin
from dse_engine.examples import paper_problem
from dse_engine.model.options import DesignOptions

NOISE = {"process": 0.01, "measurement": 0.1}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="10x5,20x10,30x10,40x10", help="rings as <nodes>x<states>, comma-separated")
    arguments = parser.parse_args()
    cases = [(f"paper {case}", paper_problem(case)) for case in ("gb", "ga", "ga_c4prime")]
    for size in arguments.sizes.split(","):
        nodes, states = (int(v) for v in size.split("x"))
        cases.append((f"ring_problem({nodes}, {states})", ring_problem(nodes, states)))
    print(f"performance() computes loss_margin, when asked for, up to N·n_x = {MAX_LOSS_STATES}")
    header = (
        "problem",
        "N·n_x",
        "design s",
        "loss_margin",
        "loss_floor",
        "ρ(T) evals",
        "margin s",
        "ρ(T_p) s",
        "MSE s",
    )
    print(f"{header[0]:<24} " + " ".join(f"{h:>12}" for h in header[1:]))
    for name, problem in cases:
        start = time.perf_counter()
        gains = design(problem).numeric_gains(problem)
        designed = time.perf_counter() - start
        start = time.perf_counter()
        margin = loss_margin(problem, gains)
        elapsed = time.perf_counter() - start
        value = "null" if margin.value is None else f"{margin.value:.6g}"
        row = f"{name:<24} {problem.stacked_states:>12} {designed:>12.2f} {value:>12} {loss_floor(problem):>12.4g}"
        row += f" {margin.evaluations:>12} {elapsed:>12.2f}"
        if margin.value is not None:
            lossy = problem.with_options(DesignOptions(noise=NOISE, link_loss=margin.value / 2))
            evaluation = Evaluation(lossy, gains)
            start = time.perf_counter()
            evaluation.mean_square_radius  # noqa: B018 (computed and kept)
            radius_time = time.perf_counter() - start
            start = time.perf_counter()
            mse, note = evaluation.lossy_mse()
            row += f" {radius_time:>12.2f} {time.perf_counter() - start:>12.2f}"
            if mse is None:
                row += f"  ({note})"
        print(row, flush=True)
        if margin.note:
            print(f"  note: {margin.note}")


if __name__ == "__main__":
    main()
