"""Designs for lossy links: the loss margin of the default design against that of a design for options.link_loss.

    OPENBLAS_CORETYPE=Haswell OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/lossy_design_benchmark.py \
        [--nodes 3,4,5,6,10] [--link-loss 0.6] [--objective feasible]

The plants are benchmarks/problems.py's lossy_ring_problem (tests/test_lossy_design.py uses them too): an
unstable 3-state plant (ρ(A) = 1.5, seed 3) on a bidirectional ring, node i measuring coordinate i mod 3. For
each: the default design (no link_loss) and its loss margin, then the design with link_loss (the objective asked
for), its exact ρ(T_p) at that loss and its margin, each with its seconds (the margin's computation included, as
in every result).
"""

from __future__ import annotations

import argparse
import time

from problems import lossy_ring_problem

from dse_engine import design
from dse_engine.model.options import DesignOptions, NoiseSpec


def figure(value: float | None) -> str:
    return "null" if value is None else f"{value:.4g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", default="3,4,5,6,10", help="ring sizes, comma-separated")
    parser.add_argument("--link-loss", type=float, default=0.6)
    parser.add_argument("--objective", default="feasible", choices=("feasible", "fastest", "min_variance"))
    arguments = parser.parse_args()
    noise = NoiseSpec(process=1.0, measurement=0.1)
    loss = arguments.link_loss
    header = ("nodes", "N·n_x", "default margin", "s", "outcome", f"ρ(T) at {loss:g}", "lossy margin", "s")
    print(f"objective {arguments.objective}, link_loss {loss:g}")
    print(" ".join(f"{h:>14}" for h in header))
    for nodes in (int(v) for v in arguments.nodes.split(",")):
        problem = lossy_ring_problem(nodes)
        start = time.perf_counter()
        default = design(problem, DesignOptions(noise=noise, loss_margin=True))  # the margin only when asked
        default_seconds = time.perf_counter() - start
        start = time.perf_counter()
        lossy = design(problem, DesignOptions(noise=noise, link_loss=loss, objective=arguments.objective))
        lossy_seconds = time.perf_counter() - start
        performance = lossy.performance
        row = (
            str(nodes),
            str(problem.stacked_states),
            figure(default.performance.loss_margin if default.performance else None),
            f"{default_seconds:.1f}",
            lossy.outcome.value,
            figure(performance.mean_square_spectral_radius if performance else None),
            figure(performance.loss_margin if performance else None),
            f"{lossy_seconds:.1f}",
        )
        print(" ".join(f"{cell:>14}" for cell in row), flush=True)


if __name__ == "__main__":
    main()
