"""The figures of min_variance under bursty loss in docs/guide/lost-messages.md: on an unstable ring, the exact
bursty MSE of the feasible design, of the min-variance SDP's design and of the descent on the exact Markov MSE,
against the information floor; and what the same descent does from the independent-loss design at the mean rate.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/bursty_min_variance.py

The ring is unstable_ring_problem(0, 3, 2, 1.18) of benchmarks/problems.py (3 nodes, 3 edges, N·n_x = 6), every
edge good → bad with probability 0.03 per step and bad → good with 0.3 (mean loss 1/11, 8 loss modes), under two
noise levels. Every MSE is recomputed from the returned gains (dse_engine.checks.evaluation); times are of whole
designs.
"""

from __future__ import annotations

import re
import time

import numpy as np
from problems import unstable_ring_problem

from dse_engine import design
from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.information_floor import information_floor_mse
from dse_engine.model.options import DesignOptions, NoiseSpec
from dse_engine.synthesis.markov_descent import descend_markov_mse

BURSTY = {"model": "gilbert_elliott", "p_fail": 0.03, "p_recover": 0.3}
NOISES = (NoiseSpec(process=0.1, measurement=0.1), NoiseSpec(process=0.01, measurement=0.1))


def exact_mse(problem, gains) -> float:
    return float(np.sum(Evaluation(problem, gains).lossy_mse()[0]))


def figures(noise: NoiseSpec) -> dict:
    """The case's MSEs, the descent's account and the designs' times."""
    found = {}
    for objective in ("feasible", "min_variance"):
        options = DesignOptions(noise=noise, link_loss=BURSTY, objective=objective)
        problem = unstable_ring_problem(0, 3, 2, 1.18, options)
        start = time.perf_counter()
        result = design(problem)
        found[f"{objective}_seconds"] = time.perf_counter() - start
        found[objective] = exact_mse(problem, result.numeric_gains(problem))
    (row,) = [row for row in result.history if row.program == "min_variance_descent"]
    found["descent"] = row.note
    found["before"] = float(re.search(r"exact MSE ([\d.]+) →", row.note)[1])  # the kept design's, descended from
    found["floor"] = sum(information_floor_mse(problem).values())
    independent = problem.with_options(problem.options.model_copy(update={"link_loss": float(problem.link_loss[0])}))
    gains = design(independent).numeric_gains(independent)
    found["independent"] = exact_mse(independent, gains)
    found["independent_descended"] = exact_mse(independent, descend_markov_mse(independent, gains).gains)
    return found


def main() -> None:
    for noise in NOISES:
        found = figures(noise)
        print(f"Σ_w = {noise.process}·I, Σ_v = {noise.measurement}: exact bursty MSE (Σ_i)")
        print(f"  feasible {found['feasible']:.5g} ({found['feasible_seconds']:.1f} s)")
        print(f"  before the descent {found['before']:.5g}")
        print(f"  min_variance {found['min_variance']:.5g} ({found['min_variance_seconds']:.1f} s)")
        print(f"  information floor {found['floor']:.5g}")
        print(f"  {found['descent']}")
        print(
            f"  independent loss at the mean rate: min_variance {found['independent']:.5g}, the same descent from it"
            f" {found['independent_descended']:.5g}"
        )


if __name__ == "__main__":
    main()
