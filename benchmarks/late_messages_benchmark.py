"""Late messages: what delays do to designed gains, and designs made for them (options.link_delay).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/late_messages_benchmark.py \
        [--image docs/images/late_messages.png] [--runs 10000]

Part 1, the paper's G_b (no noise): ρ of the delayed error system of the default design with every message d
steps late, and the design for d (options.link_delay = d): its time, ρ and certified decay rate.
Part 2, a small unstable ring (noise 0.01/0.1): the steady-state MSE, summed over nodes, of the default design
and of min_variance designed for each delay, against the information floor with the delays; each exact MSE is
checked by a Monte Carlo estimate (runs × 1000 steps, the mean over the last half). The picture plots part 2.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dse_engine import DesignOptions, Problem, design, paper_problem
from dse_engine.checks.delays import delay_figures
from dse_engine.checks.information_floor import information_floor_mse
from dse_engine.simulation.delayed import DelayedRecursion
from dse_engine.simulation.draws import Draws
from dse_engine.simulation.montecarlo import monte_carlo

NOISE = {"process": 0.01, "measurement": 0.1}
DELAYS = (0, 1, 2, 3)


def small_ring() -> Problem:
    """Four nodes on a ring with one chord, two states (ρ(A) = 1.3), each node one random direction."""
    rng = np.random.default_rng(2)
    A = rng.standard_normal((2, 2))
    A *= 1.3 / max(abs(np.linalg.eigvals(A)))
    C = [rng.standard_normal((1, 2)) for _ in range(4)]
    ids = ["1", "2", "3", "4"]
    edges = [("1", "2"), ("2", "3"), ("3", "4"), ("4", "1"), ("1", "3")]
    return Problem.build(A, C, edges, node_ids=ids, options=DesignOptions(noise=NOISE))


def monte_carlo_mse(problem: Problem, gains, delays, runs: int) -> float:
    recursion = DelayedRecursion(problem, gains, delays)
    draws = Draws(problem.noise, np.zeros(len(problem.edges)), runs, 1000, seed=1, width=recursion.states)
    e0 = np.zeros((runs, problem.stacked_states))
    stats = monte_carlo(recursion.advance, recursion.start(e0), np.zeros((runs, problem.n_nodes)), draws, np.inf)
    return float(stats.steady_state_mse.sum())


def paper_case() -> None:
    problem = paper_problem("gb")
    gains = design(problem).numeric_gains(problem)
    print("G_b, every message d steps late (no noise)")
    print(f"{'d':>2} {'ρ default':>10} {'design for d':>13} {'seconds':>8} {'ρ':>9} {'certified λ':>12}")
    for d in (*DELAYS, 4):
        default = delay_figures(problem, gains, [d] * len(problem.edges)).spectral_radius
        if d == 0:
            print(f"{d:>2} {default:>10.4g}  (the default design itself)")
            continue
        started = time.perf_counter()
        result = design(problem, problem.options.model_copy(update={"link_delay": d}))
        seconds = time.perf_counter() - started
        if result.feasible:
            figures = (result.performance.spectral_radius, result.certificate.rate_bound)
            print(f"{d:>2} {default:>10.4g} {'feasible':>13} {seconds:>8.2f} {figures[0]:>9.4g} {figures[1]:>12.4g}")
        else:
            print(f"{d:>2} {default:>10.4g} {result.outcome.value:>13} {seconds:>8.2f}")


def ring_case(runs: int) -> dict[str, list[float]]:
    problem = small_ring()
    default = design(problem).numeric_gains(problem)
    series: dict[str, list[float]] = {"default design": [], "min_variance for the delay": [], "information floor": []}
    print(f"\nsmall unstable ring (N = 4, n_x = 2, ρ(A) = 1.3), noise {NOISE}; Monte Carlo: {runs} runs")
    print(f"{'d':>2} {'default MSE':>12} {'MC':>9} {'designed MSE':>13} {'MC':>9} {'seconds':>8} {'floor':>9}")
    for d in DELAYS:
        delays = [d] * len(problem.edges)
        figures = delay_figures(problem, default, delays)
        started = time.perf_counter()
        options = problem.options.model_copy(update={"objective": "min_variance", "link_delay": d or None})
        result = design(problem, options)
        seconds = time.perf_counter() - started
        designed = result.numeric_gains(problem)
        designed_mse = float(sum(delay_figures(problem, designed, delays).node_mse))
        floor = sum(information_floor_mse(problem, link_delay=delays).values())
        default_mse = figures.steady_state_mse if figures.stable else float("inf")
        checks = [monte_carlo_mse(problem, gains, delays, runs) for gains in (default, designed)]
        default_mc = checks[0] if figures.stable else float("nan")
        print(
            f"{d:>2} {default_mse:>12.4g} {default_mc:>9.4g} {designed_mse:>13.4g} {checks[1]:>9.4g}"
            f" {seconds:>8.2f} {floor:>9.4g}"
        )
        for name, value in zip(series, (default_mse, designed_mse, floor), strict=True):
            series[name].append(value)
    return series


def draw(series: dict[str, list[float]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 4.2), dpi=120)
    for (name, values), marker in zip(series.items(), "osd", strict=True):
        diverged = [d for d, value in zip(DELAYS, values, strict=True) if not np.isfinite(value)]
        label = f"{name} (diverges from d = {diverged[0]})" if diverged else name
        axes.semilogy(DELAYS, values, marker=marker, label=label)
    axes.set_xticks(DELAYS)
    axes.set_xlabel("every message d steps late")
    axes.set_ylabel("steady-state MSE, summed over nodes")
    axes.set_title("A small unstable ring: late messages and designs made for them")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path)
    print(f"\nwrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image", help="write the picture of part 2 here (PNG)")
    parser.add_argument("--runs", type=int, default=10_000, help="Monte Carlo runs per check")
    arguments = parser.parse_args()
    paper_case()
    series = ring_case(arguments.runs)
    if arguments.image:
        draw(series, arguments.image)


if __name__ == "__main__":
    main()
