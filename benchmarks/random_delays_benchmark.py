"""Random delays: the exact mean-square figures of given gains against Monte Carlo (link_delay random).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/random_delays_benchmark.py [--runs 10000]

Part 1, the small unstable ring of late_messages_benchmark (noise 0.01/0.1), its default design: under each law
of delays (the same law on every edge, the probabilities of 0, 1, … steps) ρ of the second-moment map, the exact
steady-state MSE summed over nodes and its Monte Carlo estimate (runs × 400 steps, the mean over the last half),
with the time of the exact figures. Part 2, the paper's G_b (noise 0.01/0.1), its default design: ρ and whether
it is proven mean-square stable, with the time. Part 3, designs for random delays (options.link_delay random):
the ring's feasible and min_variance designs and G_b's feasible design, their outcome, ρ(T), exact MSE and time.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.late_messages_benchmark import NOISE, small_ring
from dse_engine import DesignOptions, design, paper_problem
from dse_engine.checks.random_delays import random_delay_figures
from dse_engine.simulation.delayed import RandomDelayRecursion
from dse_engine.simulation.draws import Draws
from dse_engine.simulation.montecarlo import monte_carlo

RING_LAWS = ((1.0,), (0.0, 1.0), (0.0, 0.0, 1.0), (0.5, 0.3, 0.2), (0.2, 0.5, 0.3), (0.6, 0.0, 0.0, 0.4))
G_B_LAWS = ((0.5, 0.5), (0.4, 0.3, 0.3), (0.7, 0.1, 0.1, 0.1), (0.05, 0.05, 0.1, 0.8))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10_000)
    args = parser.parse_args()
    problem = small_ring()
    gains = design(problem).numeric_gains(problem)
    print("small ring, default design: law | ρ(T) | exact MSE | Monte Carlo | ratio | seconds (exact)")
    for law in RING_LAWS:
        laws = [law] * len(problem.edges)
        started = time.perf_counter()
        figures = random_delay_figures(problem, gains, laws)
        seconds = time.perf_counter() - started
        recursion = RandomDelayRecursion(problem, gains, laws, seed=1)
        draws = Draws(problem.noise, np.zeros(len(problem.edges)), args.runs, 400, seed=2, width=recursion.states)
        e0 = np.zeros((args.runs, problem.stacked_states))
        stats = monte_carlo(
            recursion.advance, recursion.start(e0), np.zeros((args.runs, problem.n_nodes)), draws, np.inf
        )
        estimate = float(np.sum(stats.steady_state_mse))
        exact = figures.steady_state_mse
        ratio = f"{estimate / exact:.4f}" if exact else "-"
        print(f"{law} | {figures.mean_square_radius:.4g} | {exact} | {estimate:.4g} | {ratio} | {seconds:.2f}")
    gb = paper_problem("gb").with_options(DesignOptions(noise=NOISE))
    gains = design(gb).numeric_gains(gb)
    print("G_b, default design: law | states | ρ(T) | proven stable | seconds")
    for law in G_B_LAWS:
        started = time.perf_counter()
        figures = random_delay_figures(gb, gains, [law] * len(gb.edges))
        seconds = time.perf_counter() - started
        radius = figures.mean_square_radius
        print(f"{law} | {figures.augmented_states} | {radius:.4g} | {figures.stable} | {seconds:.2f}")
    designs()


def designs() -> None:
    """Part 3: designs for random delays."""
    print("designs for random delays: case | law | objective | outcome | ρ(T) | exact MSE | seconds")
    ring = small_ring()
    cases = [("ring", ring, law, objective) for law in RING_DESIGN_LAWS for objective in ("feasible", "min_variance")]
    cases += [("G_b", paper_problem("gb"), law, "feasible") for law in G_B_DESIGN_LAWS]
    for name, problem, law, objective in cases:
        delays = {"model": "random", "probabilities": list(law)}
        options = DesignOptions.model_validate(
            {**problem.options.model_dump(), "objective": objective, "link_delay": delays}
        )
        started = time.perf_counter()
        result = design(problem.with_options(options))
        seconds = time.perf_counter() - started
        performance = result.performance
        radius = performance.mean_square_spectral_radius if performance else None
        mse = sum(performance.steady_state_mse.values()) if performance and performance.steady_state_mse else None
        print(f"{name} | {law} | {objective} | {result.outcome} | {radius} | {mse} | {seconds:.1f}")


RING_DESIGN_LAWS = ((0.5, 0.3, 0.2), (0.2, 0.0, 0.0, 0.8))
G_B_DESIGN_LAWS = ((0.7, 0.1, 0.1, 0.1), (0.2, 0.2, 0.2, 0.4))


if __name__ == "__main__":
    main()
