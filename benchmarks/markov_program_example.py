"""The example of the mode-coupled program in docs/guide/lost-messages.md: long bursts on an unstable ring, where
the designs for independent loss give no mean-square stable gains and the mode-coupled LMI does.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/markov_program_example.py

The ring is unstable_ring_problem(0, 3, 2, 1.18) of benchmarks/problems.py (3 nodes, 3 edges, λ = ±1.18 unseen by
two nodes); every edge good → bad with probability 0.1 per step, bad → good with 0.29 (mean loss 26 %, mean burst
3.4 steps). ρ is that of the Markov jump system's second-moment map (dse_engine.checks.markov_loss), of the gains of
the lossy block program at the mean loss, of the default design without loss, and of design()'s result, whose last
history row is the mode-coupled program's. The loss floor (1 − b)·λ² bounds ρ from below for any gains.
"""

from __future__ import annotations

import time

import numpy as np
from problems import unstable_ring_problem

from dse_engine import design
from dse_engine.checks.evaluation import Evaluation
from dse_engine.model.options import DesignOptions
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.markov_program import MarkovProgram

BURSTY = {"model": "gilbert_elliott", "p_fail": 0.1, "p_recover": 0.29}


def example() -> dict:
    """ρ of the Markov map for the mean-loss design, the default design and the design, and the design's figures."""
    problem = unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(link_loss=BURSTY))
    mean_loss = BlockProgram(problem)
    mean_loss.solve()
    default = design(problem.with_options(DesignOptions())).numeric_gains(problem)
    started = time.perf_counter()
    result = design(problem)
    seconds = time.perf_counter() - started
    solve = MarkovProgram(problem).solve()
    unstable = float(np.max(np.abs(np.linalg.eigvals(problem.A))))
    return {
        "problem": problem,
        "result": result,
        "mean_loss": float(problem.link_loss[0]),
        "mean_loss_radius": Evaluation(problem, mean_loss.iterate().gains).mean_square_radius,
        "default_radius": Evaluation(problem, default).mean_square_radius,
        "radius": result.performance.mean_square_spectral_radius if result.performance else None,
        "spectral_radius": result.verification.spectral_radius if result.verification else None,
        "floor": (1 - BURSTY["p_recover"]) * unstable**2,
        "design_seconds": seconds,
        "solve_seconds": solve.seconds,
    }


def main() -> None:
    figures = example()
    result = figures["result"]
    print(f"mean loss {figures['mean_loss']:.4f} on every edge, bursts of {1 / BURSTY['p_recover']:.3g} steps")
    print(f"ρ of the Markov map: mean-loss design {figures['mean_loss_radius']:.6g}")
    print(f"  default design {figures['default_radius']:.6g}")
    print(f"  design(): {result.outcome}, last row {result.history[-1].program}, ρ {figures['radius']:.6g}")
    print(f"  ρ(S) {figures['spectral_radius']:.4g}; the loss floor (1 − b)·λ² = {figures['floor']:.6g}")
    print(f"design {figures['design_seconds']:.1f} s; the mode-coupled solve {figures['solve_seconds']:.2f} s")


if __name__ == "__main__":
    main()
