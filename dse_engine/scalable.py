"""The scalable rung of the ``auto`` ladder: the block factor-width-two certificate first.

From N·n_x = :data:`FACTOR_WIDTH_FROM` on, one factor-width SDP (:mod:`dse_engine.factor_width`)
costs a fraction of the full block-diagonal SDP (2.6× less at N·n_x = 100, 3.7–10× at 400,
``benchmarks/scalable_benchmark.py``) and grows about linearly with nodes and edges. It is more
conservative, so where it finds no verified gains and the block-diagonal programs are still
affordable (N·n_x ≤ ``limits.max_block_diagonal_stacked_states``) the ladder goes on to them; beyond
that its answer is final, and the outcome says which certificate was tried.
"""

from __future__ import annotations

import time

from dse_engine.factor_width import CERTIFICATE, FactorWidthDesign, design_factor_width, fastest_factor_width
from dse_engine.problem import Limits, Problem
from dse_engine.result import DesignResult, Outcome
from dse_engine.run import DesignRun

FACTOR_WIDTH_FROM = 100  # N·n_x from which auto tries the factor-width certificate first
FASTEST_TOLERANCE = 0.05  # width of the final bracket on λ: every step is one large SDP


def takes_the_scalable_rung(problem: Problem, limits: Limits) -> bool:
    """Whether ``design`` starts with (or, for ``lyapunov: factor_width``, uses only) the factor-width certificate."""
    options = problem.options
    if options.lyapunov == "factor_width":
        return True
    stacked = problem.n_nodes * problem.n_states
    if options.lyapunov != "auto" or stacked < FACTOR_WIDTH_FROM or options.objective == "min_variance":
        return False
    # fastest runs its bisection on the less conservative block-diagonal program wherever that is affordable.
    return options.objective == "feasible" or stacked > limits.max_block_diagonal_stacked_states


def final(problem: Problem, limits: Limits) -> bool:
    """Whether the factor-width answer is the design's answer (no block-diagonal program after it)."""
    stacked = problem.n_nodes * problem.n_states
    return problem.options.lyapunov == "factor_width" or stacked > limits.max_block_diagonal_stacked_states


def design_scalable(run: DesignRun, limits: Limits) -> DesignResult | None:
    """The factor-width design, or None when the ladder should go on to the block-diagonal programs."""
    problem = run.problem
    started = time.perf_counter()
    if problem.options.objective == "fastest":
        search = fastest_factor_width(problem, tolerance=FASTEST_TOLERANCE)
        for attempt in search.tried:
            _record(run, attempt, started)
        chosen = search.best or (search.tried[-1] if search.tried else None)
    else:
        chosen = design_factor_width(problem, problem.options.rate)
        _record(run, chosen, started)
    run.result.start = CERTIFICATE
    if chosen is not None and chosen.verified:
        how = "from the block factor-width-two certificate" + (f" at λ = {chosen.rate:.6g}" if chosen.rate else "")
        return run.conclude(chosen.iterate, how, lyapunov=CERTIFICATE)
    if not final(problem, limits):
        return None
    if chosen is None:
        return run.end(Outcome.SOLVER_FAILED, "The block factor-width-two SDP was not solved.")
    run.result.verification = chosen.verification
    if chosen.report.infeasible:
        outcome = Outcome.LMI_INFEASIBLE
    elif chosen.iterate is None:
        outcome = Outcome.SOLVER_FAILED
    else:
        outcome = Outcome.NOT_FOUND
    stacked = problem.n_nodes * problem.n_states
    beyond = (
        f" At N·n_x = {stacked} the full block-diagonal SDP is not affordable"
        f" (above {limits.max_block_diagonal_stacked_states})."
        if problem.options.lyapunov == "auto"
        else ""
    )
    return run.end(outcome, chosen.message + beyond)


def _record(run: DesignRun, attempt: FactorWidthDesign, started: float) -> None:
    run.record(len(run.result.history), attempt.report, attempt.iterate, started, CERTIFICATE)
