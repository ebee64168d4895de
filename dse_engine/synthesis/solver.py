"""One SDP solve as dse reports it: the solver's status, value and time, never an exception; and the point it gives.

Every program of the ladder (the CCL steps of Algorithm 1, the block programs) is solved here, with Clarabel
unless a rung asks for SCS.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix

USABLE_STATUSES = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
INFEASIBLE_STATUSES = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
# SCS is a first-order method: tighter than its defaults, bounded in iterations; its answers are verified anyway.
SOLVER_SETTINGS = {"SCS": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 5_000}}
# Clarabel's quick settings, for searches that solve many programs and verify every answer (fastest's rate search):
# QDLDL instead of faer and no iterative refinement make a block-program solve 1.6–1.9× faster at the same interior-
# point iterations (benchmarks/solver_settings_benchmark.py), at the price of accuracy the verification makes up for.
QUICK_CLARABEL = {"direct_solve_method": "qdldl", "iterative_refinement_enable": False}


@dataclass(frozen=True)
class SolveReport:
    """What one SDP solve returned. ``status`` is cvxpy's, or ``"error"``."""

    status: str
    objective: float | None
    seconds: float
    error: str | None = None

    @property
    def usable(self) -> bool:
        return self.status in USABLE_STATUSES

    @property
    def infeasible(self) -> bool:
        return self.status in INFEASIBLE_STATUSES


def solve(
    program: cp.Problem, solver: str = "CLARABEL", max_iterations: int | None = None, quick: bool = False
) -> SolveReport:
    """Solve with Clarabel (or ``solver``); solver trouble becomes a status, never an exception.

    ``max_iterations`` (Clarabel's max_iter; its default is 200) ends a solve early with status user_limit;
    ``quick`` uses Clarabel's quick settings (:data:`QUICK_CLARABEL`).
    """
    settings = dict(SOLVER_SETTINGS.get(solver, {}))
    if solver == "CLARABEL":
        if quick:
            settings.update(QUICK_CLARABEL)
        if max_iterations is not None:
            settings["max_iter"] = max_iterations
    started = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate" is kept as the status optimal_inaccurate.
            warnings.simplefilter("ignore", UserWarning)
            program.solve(solver=solver, **settings)
    except cp.error.SolverError as error:
        return SolveReport("error", None, time.perf_counter() - started, solver_reason(error))
    seconds = time.perf_counter() - started
    objective = float(program.value) if program.status in USABLE_STATUSES else None
    return SolveReport(program.status, objective, seconds)


def solver_reason(error: Exception) -> str:
    """The solver's own reason, without cvxpy's advice to its programmer ("Try another solver, or solve
    with verbose=True"), which a user of dse cannot follow; dse says itself what it tried."""
    text = str(error)
    for advice in ("Try another solver", "try another solver", "Solve with verbose=True", "solve with verbose=True"):
        text = text.split(advice)[0]
    return text.strip().rstrip(".,;") or type(error).__name__


@dataclass(frozen=True)
class Iterate:
    """One point of Algorithm 1: the Lyapunov pair (Q, P) and the gains."""

    Q: Matrix
    P: Matrix
    gains: Gains
