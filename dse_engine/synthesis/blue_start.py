"""The rung action of the start without an SDP: the fixed point of the best linear unbiased combination.

:func:`~dse_engine.synthesis.blue.blue_fixed_point` gives gains whose steady-state MSE is near the information
floor on many plants, at the cost of an N·n_x × N·n_x covariance recursion (no SDP: a few hundred MB where the
block-diagonal SDP needs tens of GB). They carry no guarantee: the rung keeps them only if they pass the
independent verification, with the verification's own Stein solution X − SᵀXS = I as their Lyapunov matrix (a
full Q). Without noise covariances (the default objective) the recursion runs on unit noise: its gains are then
one stable design among many, which is all ``feasible`` asks.
"""

from __future__ import annotations

import numpy as np

from dse_engine.checks.verification import verify_gains
from dse_engine.model.gains import Gains
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem
from dse_engine.model.weights import consensus_weights
from dse_engine.synthesis.blue import blue_fixed_point
from dse_engine.synthesis.ladder import Rung
from dse_engine.synthesis.result import Outcome
from dse_engine.synthesis.run import Step
from dse_engine.synthesis.solver import Iterate, SolveReport
from dse_engine.synthesis.state import DesignState, Kept

HOW = "from the fixed point of the best linear unbiased combination at each node (no SDP)"
OPEN_LOOP_HOW = "from the open-loop prediction (no measurement or disagreement gains; the plant is stable)"


def unit_noise(problem: Problem) -> Noise:
    """Σ_w = I and Σ_i = I: the recursion's weights where the problem has no noise covariances."""
    n = problem.n_states
    return Noise(np.eye(n), tuple(np.eye(c.shape[0]) for c in problem.C))


def fixed_point_start(state: DesignState, rung: Rung) -> None:
    """Run the recursion (the rung's budget), verify its last gains and keep them if they pass."""
    if state.stopped():
        return
    problem = state.problem
    noise = problem.noise if problem.noise is not None else unit_noise(problem)
    found = blue_fixed_point(problem, noise, iterations=rung.settings["iterations"], stop=state.run.stop_requested)
    if state.stopped():
        return
    check = verify_gains(problem, found.gains)
    Q = check.stein if check.passed else None
    point = Iterate(Q=Q, P=np.linalg.inv(Q), gains=found.gains) if Q is not None else None
    covariance = check.dynamics.covariance() if problem.noise is not None else None
    objective = float(np.trace(covariance)) if covariance is not None else None  # the exact MSE, with noise
    note = found.describe()
    if point is not None:
        note += "; its gains pass the independent verification: kept"
    else:
        note += "; not kept: they fail the independent verification (" + "; ".join(check.verification.reasons) + ")"
    report = SolveReport("certified" if point is not None else "uncertified", objective, 0.0)
    state.run.record(Step(rung.program, report, objective, point, check.dynamics, found.gains, note=note))
    if point is not None:
        state.kept = Kept(point, HOW, "full", check)
        return
    message = (
        f"The gains {HOW} fail the independent verification ({'; '.join(check.verification.reasons)}), and no"
        " later rung of the plan gave verified gains."
    )
    if skipped := [later for later in state.plan.rungs if later.skipped]:
        message += (
            " Not run: "
            + "; ".join(f"{later.program.value} ({later.skipped})" for later in skipped)
            + ". Raise the design's memory budget (DesignLimits.memory_budget_mb; DSE_DESIGN_MEMORY_MB on the"
            " service) or design a smaller network."
        )
    state.failure = lambda: state.run.end(Outcome.NOT_FOUND, message, check.verification)


def open_loop_start(state: DesignState, rung: Rung) -> None:
    """L_i = 0 and M_ij = 0 with W uniform: S = W⊗A, whose eigenvalues are those of W times those of A, so it is
    stable whenever A is (W is row-stochastic, ρ(W) = 1). A start the descent can improve on, verified like any
    other; nothing is recorded when ρ(A) ≥ 1 (the rung's condition, which the plan cannot test without numerics)."""
    problem = state.problem
    if state.stopped() or not np.max(np.abs(np.linalg.eigvals(problem.A))) < 1:
        return
    n = problem.n_states
    gains = Gains(
        W=consensus_weights(problem, "uniform"),
        L=tuple(np.zeros((n, c.shape[0])) for c in problem.C),
        M=tuple(np.zeros((n, n)) for _ in problem.edges),
    )
    check = verify_gains(problem, gains)
    Q = check.stein if check.passed else None
    point = Iterate(Q=Q, P=np.linalg.inv(Q), gains=gains) if Q is not None else None
    note = "kept" if point is not None else "not kept: " + "; ".join(check.verification.reasons)
    report = SolveReport("certified" if point is not None else "uncertified", None, 0.0)
    state.run.record(Step(rung.program, report, None, point, check.dynamics, gains, note=note))
    if point is not None:
        state.kept = Kept(point, OPEN_LOOP_HOW, "full", check)
