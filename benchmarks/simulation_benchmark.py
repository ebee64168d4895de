"""Time the stochastic simulation and a comparison of estimators on the paper's G_b; print tables.

    python benchmarks/simulation_benchmark.py           # 100 runs × 10⁴ steps; memory up to 10⁵ steps
    python benchmarks/simulation_benchmark.py --quick   # 100 runs × 10³ steps; memory up to 10⁴ steps

The gains are dse_engine.design(paper_problem("gb")) with default options; the
noise is Σ_w = 0.01 I, Σ_i = 0.1 (the paper gives none). Wall time is the best of
``--repeat`` runs (the machine may be shared); CPU time is that run's process time,
which counts every BLAS thread. Memory is the tracemalloc peak of one call, with
the part that is the answer itself (O(T·N)) shown apart from the work arrays.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from dse_engine import design, paper_problem
from dse_engine.baselines.comparison import BUILT_IN, ComparisonOptions, compare
from dse_engine.simulation.stochastic import StochasticLimits, StochasticOptions, simulate_stochastic

NOISE = {"process": 0.01, "measurement": 0.1}


def timed(function, repeat: int) -> tuple[float, float, object]:
    best_wall, best_cpu, value = float("inf"), float("inf"), None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        value = function()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        if wall < best_wall:
            best_wall, best_cpu = wall, cpu
    return best_wall, best_cpu, value


def peak_mb(function) -> float:
    tracemalloc.start()
    function()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--runs", type=int, default=100)
    arguments = parser.parse_args()
    steps = 1_000 if arguments.quick else 10_000
    runs = arguments.runs

    problem = paper_problem("gb")
    started = time.perf_counter()
    result = design(problem)
    print(
        f"design of G_b: {result.outcome.value}, ρ(S) = {result.verification.spectral_radius:.4f},"
        f" {time.perf_counter() - started:.1f} s"
    )
    gains = result.numeric_gains(problem)
    N = problem.n_nodes

    print(f"\nsimulate_stochastic, {runs} runs × {steps} steps of G_b")
    print(f"{'link_loss':>10} {'wall s':>8} {'cpu s':>8} {'diverged at':>12} {'loss rate':>10}")
    for loss in (0.0, 0.01):
        options = StochasticOptions(noise=NOISE, runs=runs, seed=1, link_loss=loss)
        wall, cpu, answer = timed(lambda o=options: simulate_stochastic(problem, gains, steps, o), arguments.repeat)
        rate = answer.realised_loss_rate
        print(f"{loss:>10} {wall:>8.3f} {cpu:>8.3f} {answer.diverged_at!s:>12} {rate:>10.5f}")

    answer = simulate_stochastic(problem, gains, steps, StochasticOptions(noise=NOISE, runs=runs, seed=1))
    print("\nsteady-state MSE, Monte Carlo against exact (Lyapunov), no loss")
    print(f"{'node':>5} {'monte carlo':>14} {'exact':>14} {'std error':>12} {'z':>6}")
    for node_id in problem.node_ids:
        mc, exact = answer.steady_state_mse[node_id], answer.exact_steady_state_mse[node_id]
        stderr = answer.steady_state_stderr[node_id]
        print(f"{node_id:>5} {mc:>14.6g} {exact:>14.6g} {stderr:>12.3g} {(mc - exact) / stderr:>6.2f}")

    print(f"\nthe design under lost messages, {runs} runs × {steps} steps: worst node's steady-state MSE")
    print("(exact with loss: the second moment; '-' where the errors are not mean-square stable)")
    print(f"{'link_loss':>10} {'monte carlo':>12} {'exact, loss':>12} {'exact, none':>12} {'diverged at':>12}")
    for loss in (0.0, 0.001, 0.005, 0.01, 0.03, 0.1):
        options = StochasticOptions(noise=NOISE, runs=runs, seed=1, link_loss=loss)
        answer = simulate_stochastic(problem, gains, steps, options)
        values = [value for value in answer.steady_state_mse.values() if value is not None]
        worst = f"{max(values):.4g}" if values else "-"
        lossy = list(answer.exact_lossy_steady_state_mse.values())
        lossy = "-" if None in lossy else f"{max(lossy):.4g}"
        exact = max(answer.exact_steady_state_mse.values())
        print(f"{loss:>10} {worst:>12} {lossy:>12} {exact:>12.4g} {answer.diverged_at!s:>12}")

    print(f"\nmemory of one call, {runs} runs, no loss (answer = 4 series of (T+1)·N floats as Python lists)")
    print(f"{'steps':>8} {'peak MB':>9} {'answer MB':>10} {'work MB':>8}")
    longest = StochasticLimits(max_steps=steps * 10)  # above the default limit, as DSE_MAX_SIMULATION_STEPS may set
    for length in (steps // 10, steps, steps * 10):
        options = StochasticOptions(noise=NOISE, runs=runs, seed=1)
        peak = peak_mb(lambda o=options, t=length: simulate_stochastic(problem, gains, t, o, limits=longest))
        answer_mb = peak_mb(lambda t=length: [np.zeros(t + 1).tolist() for _ in range(4 * N)])
        print(f"{length:>8} {peak:>9.1f} {answer_mb:>10.1f} {peak - answer_mb:>8.1f}")

    print(f"\ncompare on G_b, {runs} runs × {steps} steps, same draws for every estimator")
    print(f"{'estimator':>18} {'wall s':>8} {'status':>15} {'mean MSE':>12} {'worst MSE':>12}")
    for name in ("design", *BUILT_IN):
        options = ComparisonOptions(noise=NOISE, runs=runs, steps=steps, seed=1, estimators=[name])
        wall, _, comparison = timed(lambda o=options: compare(problem, {"design": gains}, o), 1)
        row, estimator = comparison.summary[0], comparison.estimators[name]
        mean = "-" if row.mean_mse is None else f"{row.mean_mse:.4g}"
        worst = "-" if row.worst_mse is None else f"{row.worst_mse:.4g}"
        print(f"{name:>18} {wall:>8.3f} {estimator.status:>15} {mean:>12} {worst:>12}")
        if estimator.message:
            print(f"{'':>18} {estimator.message[:150]}")
    options = ComparisonOptions(noise=NOISE, runs=runs, steps=steps, seed=1)
    wall, _, comparison = timed(lambda: compare(problem, {"design": gains}, options), 1)
    print(f"all four together: {wall:.3f} s (consensus gain ε = {comparison.consensus_gain:.4g})")
    for row in comparison.summary:
        ratio = "-" if row.ratio_to_centralized is None else f"{row.ratio_to_centralized:.4g}"
        print(f"{row.estimator:>18} ratio to centralised: {ratio}")


if __name__ == "__main__":
    main()
