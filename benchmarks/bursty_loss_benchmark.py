"""Cost of the critical curve of bursty loss: ρ of the Markov second-moment map on a 20 × 20 grid of (a, b).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/bursty_loss_benchmark.py \
        [--nodes 4 --states 15 --points 20 --workers 2]

The problem is sensor_ring_problem(nodes, states) (benchmarks/problems.py; 4 × 15: N·n_x = 60, 5 edges, so
2⁵ = 32 loss modes), designed with options.lyapunov block_diagonal (timed apart). With the same
Gilbert–Elliott chain on every edge, it times

- radius_grid (dse_engine.checks.critical_curve): ρ at points × points (a, b), a log-spaced over [10⁻³, 1],
  b over [0.05, 1], the rows split over ``workers`` processes;
- critical_curve: the critical a at each of the points values of b, by bisection (one process).

Each prints its wall time and the number of spectral radii computed.
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from problems import sensor_ring_problem

from dse_engine import Gains, design
from dse_engine.checks.critical_curve import critical_curve, radius_grid
from dse_engine.model.options import DesignOptions


def _problem(nodes: int, states: int):
    problem = sensor_ring_problem(nodes, states, options=DesignOptions(lyapunov="block_diagonal"))
    return problem, design(problem).numeric_gains(problem)


def _rows(arguments: tuple[int, int, Gains, list[float], list[float]]) -> np.ndarray:
    nodes, states, gains, fail, recover = arguments
    return radius_grid(sensor_ring_problem(nodes, states), gains, fail, recover)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=4)
    parser.add_argument("--states", type=int, default=15)
    parser.add_argument("--points", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    arguments = parser.parse_args()
    start = time.perf_counter()
    problem, gains = _problem(arguments.nodes, arguments.states)
    print(
        f"sensor_ring_problem({arguments.nodes}, {arguments.states}): N·n_x = {problem.stacked_states},"
        f" {len(problem.edges)} edges, {2 ** len(problem.edges)} loss modes; designed in"
        f" {time.perf_counter() - start:.1f} s",
        flush=True,
    )
    fail = np.geomspace(1e-3, 1.0, arguments.points).tolist()
    recover = np.linspace(0.05, 1.0, arguments.points).tolist()
    halves = [recover[k :: arguments.workers] for k in range(arguments.workers)]
    start = time.perf_counter()
    spawn = multiprocessing.get_context("spawn")  # not fork: the solver's threads may hold locks in the parent
    with ProcessPoolExecutor(arguments.workers, mp_context=spawn) as pool:
        jobs = [(arguments.nodes, arguments.states, gains, fail, half) for half in halves]
        parts = list(pool.map(_rows, jobs))
    grid = np.empty((len(recover), len(fail)))
    for k, part in enumerate(parts):
        grid[k :: arguments.workers] = part
    elapsed = time.perf_counter() - start
    print(
        f"radius_grid {arguments.points} × {arguments.points}: {elapsed:.1f} s on {arguments.workers} processes"
        f" (their start included), {np.isnan(grid).sum()} points without ρ,"
        f" {(grid < 1).sum()} mean-square stable"
    )
    start = time.perf_counter()
    curve = critical_curve(problem, gains, recover)
    print(
        f"critical_curve at {len(recover)} p_recover: {time.perf_counter() - start:.1f} s on one process,"
        f" {curve.evaluations} spectral radii"
    )
    for b, a in zip(curve.p_recover, curve.p_fail, strict=True):
        print(f"  p_recover {b:.3f}: critical p_fail {'null' if a is None else f'{a:.4g}'}")
    for note in curve.notes:
        print(f"  note: {note}")


if __name__ == "__main__":
    main()
