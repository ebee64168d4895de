"""Clarabel's careful and quick settings on the rate search's programs: iterations, seconds, the certified rate.

    python benchmarks/solver_settings_benchmark.py [--repeats 5]

The programs are those `fastest` solves on the paper's G_b (N·n_x = 25): the margin program of the rate descent
at λ = 1, 0.25 and 0.0625 and the feasibility program of the bisection at λ = 0.5, each in the coordinates of the
plant scaled by ρ(A) (the descent itself moves to the coordinates of each step's Q, so the lower λ certify
nothing here: the table is about the solver's time). Each program is solved with both settings in turn,
``--repeats`` times, so that both see the same load; the table gives the medians and the ratio careful / quick of
the seconds. The certified rate is
recomputed from the returned Q and gains (``checks.verification.certified_rate``), as the search does.
"""

from __future__ import annotations

import argparse
import statistics

from dse_engine import paper_problem
from dse_engine.checks.verification import certified_rate, error_dynamics
from dse_engine.synthesis.block_program import BlockProgram

PROGRAMS = [("margin", 1.0), ("margin", 0.25), ("margin", 0.0625), ("feasible", 0.5)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    problem = paper_problem("gb")
    print("| program | λ | settings | status | iterations | median s | careful / quick | certified λ |")
    print("|---|---|---|---|---|---|---|---|")
    for goal, rate in PROGRAMS:
        program = BlockProgram(problem, goal, plant_scaled=True, rate=rate)
        runs: dict[bool, list] = {False: [], True: []}
        for _ in range(args.repeats):
            for quick in (False, True):
                report = program.solve(rate, quick=quick)
                stats = program._program.solver_stats  # None after a solver error
                iterations = stats.num_iters if stats is not None else None
                certified = None
                if report.usable:
                    point = program.iterate()
                    certified = certified_rate(error_dynamics(problem, point.gains).S, point.Q)
                runs[quick].append((report, iterations, certified))
        median = {quick: statistics.median(report.seconds for report, _, _ in rows) for quick, rows in runs.items()}
        for quick in (False, True):
            report, iterations, certified = runs[quick][-1]
            ratio = f"{median[False] / median[True]:.2f}" if quick else ""
            shown = "" if certified is None else f"{certified:.4g}"
            print(
                f"| {goal} | {rate:g} | {'quick' if quick else 'careful'} | {report.status} | {iterations} |"
                f" {median[quick]:.3f} | {ratio} | {shown} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
