"""Where a default design's time goes: the solver against everything around it; prints one table.

    python benchmarks/design_overhead.py                      # ring, N = 40, n = 10 (N·n_x = 400), one BLAS thread
    python benchmarks/design_overhead.py --nodes 20 --objective fastest

One ``dse_engine.design`` of benchmarks/problems.py's ring_problem in a fresh process
(OPENBLAS_NUM_THREADS = OMP_NUM_THREADS = 1 unless --blas-threads says otherwise; set before
numpy loads). Counting wrappers, installed before the design runs and each timing its own calls:

- solve + compile: every ``cvxpy.Problem.solve`` (wall clock), split into cvxpy's own
  ``compilation_time`` and Clarabel's ``solver_stats.solve_time``; building the cvxpy
  expressions before the first solve is not in it;
- verification: every call of the independent check of a set of gains (``verify``, or
  ``verify_gains`` where it exists), outermost calls only, and the Stein solves among them
  (``lyapunov_certificate``, also called by the ρ(S) polish for its full-Q certificate);
- certificate and performance: the functions ``DesignRun.conclude`` calls for a result's figures,
  and among them ``transient`` (settling_steps and peak_gain: ‖Sᵗ‖₂ for t up to 1000) and the
  spectral radii ρ(T_p) of the second-moment map (the loss margin's, none unless asked for:
  ``--loss-margin`` sets options.loss_margin).

The ratio that matters is end-to-end / (solve + compile): the design's own ``seconds`` against
the solver's, in the same run; the last line says whether it is within ``--goal`` (1.2: the
default design at N·n_x = 400 ends within 1.2× of its SDP). On a loaded host compare ratios
from one invocation, not seconds across runs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


class Clock:
    """Calls and seconds of one wrapped function, outermost calls only."""

    def __init__(self) -> None:
        self.calls = 0
        self.seconds = 0.0
        self.depth = 0

    def wrap(self, function):
        def timed(*args, **kwargs):
            if self.depth:
                return function(*args, **kwargs)
            self.depth += 1
            started = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - started
                self.calls += 1
                self.depth -= 1

        timed.__wrapped__ = function
        return timed


def install(clock: Clock, names: tuple[str, ...]) -> None:
    """Wrap every module-level binding of ``names`` in the loaded dse_engine modules (they import by name)."""
    wrapped: dict[int, object] = {}
    for module in [m for name, m in sys.modules.items() if name.startswith("dse_engine") and m is not None]:
        for name in names:
            original = module.__dict__.get(name)
            if callable(original):
                wrapped.setdefault(id(original), clock.wrap(original))
                setattr(module, name, wrapped[id(original)])


def measure(nodes: int, states: int, objective: str, lyapunov: str, loss_margin: bool = False) -> dict:
    """Run one design in this process and say where its time went."""
    started = time.perf_counter()
    import cvxpy as cp

    sys.path.insert(0, str(HERE))
    from problems import ring_problem

    # The facade is lazy: load the modules design() uses, so that the wrappers below find them.
    from dse_engine import DesignOptions, design

    imports = time.perf_counter() - started

    solves: list[dict] = []
    original_solve = cp.Problem.solve

    def solve(program, *args, **kwargs):
        began = time.perf_counter()
        try:
            return original_solve(program, *args, **kwargs)
        finally:
            stats = program.solver_stats
            solves.append(
                {
                    "wall": time.perf_counter() - began,
                    "compile": program.compilation_time or 0.0,
                    "solver": (stats.solve_time if stats is not None else None) or 0.0,
                }
            )

    cp.Problem.solve = solve
    verification, stein, figures, transient = Clock(), Clock(), Clock(), Clock()
    install(verification, ("verify", "verify_gains"))
    install(stein, ("lyapunov_certificate",))
    install(figures, ("certificate", "performance"))
    install(transient, ("transient",))
    from dse_engine.checks.second_moment import SecondMoment

    radius = Clock()
    SecondMoment.spectral_radius = radius.wrap(SecondMoment.spectral_radius)

    options = DesignOptions(objective=objective, lyapunov=lyapunov, loss_margin=loss_margin)
    problem = ring_problem(nodes, states).with_options(options)
    began = time.perf_counter()
    result = design(problem)
    end_to_end = time.perf_counter() - began
    solve_compile = sum(s["wall"] for s in solves)
    return {
        "stacked_states": problem.n_nodes * problem.n_states,
        "outcome": result.outcome.value,
        "certificate": result.certificate.lyapunov if result.certificate else None,
        "imports": imports,
        "end_to_end": end_to_end,
        "result_seconds": result.seconds,
        "history_seconds": sum(row.seconds for row in result.history),
        "solves": len(solves),
        "solve_compile": solve_compile,
        "compile": sum(s["compile"] for s in solves),
        "clarabel": sum(s["solver"] for s in solves),
        "verify_calls": verification.calls,
        "verify_seconds": verification.seconds,
        "stein_calls": stein.calls,
        "stein_seconds": stein.seconds,
        "figures_seconds": figures.seconds,
        "transient_seconds": transient.seconds,
        "radius_calls": radius.calls,
        "radius_seconds": radius.seconds,
        "ratio": end_to_end / solve_compile if solve_compile else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", type=int, default=40)
    parser.add_argument("--states", type=int, default=10)
    parser.add_argument("--objective", default="feasible", choices=["feasible", "fastest", "min_variance"])
    parser.add_argument("--lyapunov", default="auto", choices=["auto", "full", "block_diagonal", "factor_width"])
    parser.add_argument("--loss-margin", action="store_true", help="ask for the loss margin (options.loss_margin)")
    parser.add_argument("--goal", type=float, default=1.2, help="ratio end to end / (solve + compile) to stay within")
    parser.add_argument("--blas-threads", type=int, default=1, help="OPENBLAS_NUM_THREADS of the measurement")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(args.nodes, args.states, args.objective, args.lyapunov, args.loss_margin)))
        return
    threads = str(args.blas_threads)
    env = dict(os.environ, OPENBLAS_NUM_THREADS=threads, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
    command = [sys.executable, __file__, "--one", *sys.argv[1:]]
    began = time.perf_counter()
    completed = subprocess.run(command, capture_output=True, text=True, check=False, env=env)
    process = time.perf_counter() - began
    if completed.returncode != 0:
        sys.exit(completed.stderr)
    row = json.loads(completed.stdout.strip().splitlines()[-1])
    print(
        f"ring N = {args.nodes}, n = {args.states} (N·n_x = {row['stacked_states']}), objective {args.objective},"
        f" lyapunov {args.lyapunov}, {threads} BLAS thread(s): {row['outcome']}, certificate {row['certificate']}"
    )
    lines = [
        ("process (python start, imports, design, exit)", process),
        ("imports (cvxpy, dse_engine)", row["imports"]),
        ("design() end to end", row["end_to_end"]),
        ("  result.seconds", row["result_seconds"]),
        ("  sum of history rows' seconds", row["history_seconds"]),
        (f"  solve + compile ({row['solves']} cvxpy solves)", row["solve_compile"]),
        ("    of which cvxpy compile", row["compile"]),
        ("    of which Clarabel", row["clarabel"]),
        (f"  verification ({row['verify_calls']} calls)", row["verify_seconds"]),
        (f"  Stein solves ({row['stein_calls']})", row["stein_seconds"]),
        ("  certificate + performance figures", row["figures_seconds"]),
        ("    of which transient (settling, peak gain)", row["transient_seconds"]),
        (f"    of which ρ(T_p) ({row['radius_calls']}: the loss margin's)", row["radius_seconds"]),
    ]
    for label, seconds in lines:
        print(f"{label:<48} {seconds:8.2f} s")
    print(f"{'ratio end to end / (solve + compile)':<48} {row['ratio']:8.2f}")
    verdict = "within" if row["ratio"] is not None and row["ratio"] <= args.goal else "NOT within"
    print(f"{verdict} the goal of {args.goal:g}×")


if __name__ == "__main__":
    main()
