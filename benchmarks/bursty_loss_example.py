"""The worked example of bursty loss in docs/guide/lost-messages.md: an unstable ring's default design under
independent and Gilbert–Elliott loss at the same mean rate, and its critical curve.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/bursty_loss_example.py \
        [--picture docs/images/bursty_critical_curve.png]

The ring is unstable_ring_problem(0, 4, 2, 1.18) of benchmarks/problems.py (4 nodes, 5 edges, a 2-state plant
with one eigenvalue ±1.18 that nodes 2 and 4 cannot see), designed with default options, noise Σ_w = 0.01·I and
Σ_v = 0.1. Every edge: good → bad with probability 0.03 per step, bad → good with 0.3 (mean loss 1/11 ≈ 9.1 %,
mean burst 3.3); against it, independent loss at the same 1/11. The figures are exact (Markov jump system of
2⁵ loss modes, and today's second-moment map), from dse_engine.checks.markov_loss and evaluation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from problems import unstable_ring_problem

from dse_engine import design
from dse_engine.checks.critical_curve import critical_curve, radius_grid
from dse_engine.checks.evaluation import Evaluation
from dse_engine.io.plots import critical_curve_figure, render
from dse_engine.model.options import DesignOptions, NoiseSpec

BURSTY = {"model": "gilbert_elliott", "p_fail": 0.03, "p_recover": 0.3}
PICTURE_RECOVER = np.linspace(0.05, 1.0, 20)
PICTURE_FAIL = np.geomspace(1e-3, 1.0, 20)


def example() -> dict:
    """The example's figures: total steady-state MSE without loss, with independent loss at the mean rate and with
    the bursty loss, and ρ of the second-moment map under each loss model."""
    noise = NoiseSpec(process=0.01, measurement=0.1)
    problem = unstable_ring_problem(0, 4, 2, 1.18, DesignOptions(noise=noise, link_loss=BURSTY))
    gains = design(problem.with_options(DesignOptions(noise=noise))).numeric_gains(problem)
    evaluation = Evaluation(problem, gains)
    bursty, _ = evaluation.lossy_mse()
    independent, _ = evaluation.lossy_mse(problem.link_loss)
    return {
        "problem": problem,
        "gains": gains,
        "mean_loss": float(problem.link_loss[0]),
        "lossless_mse": float(evaluation.node_mse().sum()),
        "independent_mse": float(independent.sum()),
        "bursty_mse": float(bursty.sum()),
        "independent_radius": evaluation.mean_square(problem.link_loss).value,
        "bursty_radius": evaluation.mean_square_radius,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--picture", type=Path, help="write the critical-curve picture (PNG) here")
    arguments = parser.parse_args()
    figures = example()
    print(f"mean loss {figures['mean_loss']:.4f} on every edge")
    print(f"steady-state MSE (Σ_i): no loss {figures['lossless_mse']:.4g}")
    print(f"  independent loss: {figures['independent_mse']:.4g} (ρ {figures['independent_radius']:.4g})")
    print(f"  bursty loss:      {figures['bursty_mse']:.4g} (ρ {figures['bursty_radius']:.4g})")
    print(f"  ratio bursty / independent: {figures['bursty_mse'] / figures['independent_mse']:.3g}")
    curve = critical_curve(figures["problem"], figures["gains"], PICTURE_RECOVER.tolist())
    for b, a in zip(curve.p_recover, curve.p_fail, strict=True):
        print(f"  p_recover {b:.3f}: critical p_fail {'null' if a is None else f'{a:.4g}'}")
    if arguments.picture:
        grid = radius_grid(figures["problem"], figures["gains"], PICTURE_FAIL.tolist(), PICTURE_RECOVER.tolist())
        title = "Default design of the unstable 4-node ring: mean-square stable where green"
        arguments.picture.write_bytes(render(critical_curve_figure(curve, grid, PICTURE_FAIL.tolist(), title=title)))
        print(f"wrote {arguments.picture}")


if __name__ == "__main__":
    main()
