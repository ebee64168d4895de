"""Algorithm 1 of the paper: cone complementarity linearization for Theorem 1.

1. Solve the LMI (iter_LMI) for a start (Q_0, P_0).
2. While ‖Q_k P_k − I‖ > ε_tol: solve 𝒫_k (iter_opt), k ← k+1, and stop early
   once the NMI (nonlinearMI) holds, i.e. Q_k ≻ 0 and S_kᵀ Q_k S_k − Q_k ≺ 0.

Whatever stops the loop, the outcome is ``feasible`` only if the final gains
pass :func:`dse_engine.verification.verify`, which looks at the gains alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dse_engine.analysis import analyze
from dse_engine.matrices import Matrix
from dse_engine.problem import DesignOptions, Problem
from dse_engine.result import DesignResult, IterationRecord, Outcome, StopReason
from dse_engine.sdp import CCLProgram, SolveReport
from dse_engine.verification import spectral_radius, verify

IterationCallback = Callable[[IterationRecord], None]
StopRequest = Callable[[], bool]


def complementarity_gap(Q: Matrix, P: Matrix) -> float:
    """‖Q P − I‖ in the spectral norm; zero exactly when P = Q⁻¹."""
    return float(np.linalg.norm(Q @ P - np.eye(Q.shape[0]), 2))


def nmi_max_eigenvalue(S: Matrix, Q: Matrix) -> float:
    """λ_max(SᵀQS − Q); by a Schur complement the NMI holds iff Q ≻ 0 and this is < 0."""
    difference = S.T @ Q @ S - Q
    return float(np.linalg.eigvalsh((difference + difference.T) / 2)[-1])


def nmi_holds(S: Matrix, Q: Matrix) -> bool:
    return bool(np.linalg.eigvalsh(Q)[0] > 0) and nmi_max_eigenvalue(S, Q) < 0


def design(
    problem: Problem,
    options: DesignOptions | None = None,
    *,
    on_iteration: IterationCallback | None = None,
    should_stop: StopRequest | None = None,
) -> DesignResult:
    """Run Algorithm 1 on ``problem`` and verify what it finds.

    Parameters
    ----------
    problem : Problem
    options : DesignOptions, optional
        Overrides ``problem.options``.
    on_iteration : callable, optional
        Called with each :class:`IterationRecord` as soon as it exists.
    should_stop : callable, optional
        Polled before every SDP; returning True ends the run as ``cancelled``.

    Returns
    -------
    DesignResult
        Never raises for numerical trouble: solver failures are an outcome.
    """
    if options is not None:
        problem = problem.with_options(options)
    options = problem.options
    started = time.perf_counter()

    def finish(result: DesignResult) -> DesignResult:
        result.seconds = time.perf_counter() - started
        return result

    analysis = analyze(problem)
    if not analysis.necessary_conditions_hold:
        return finish(DesignResult(Outcome.NOT_DETECTABLE, " ".join(analysis.findings[:1])))

    lower_bound = 2.0 * problem.n_nodes * problem.n_states
    result = DesignResult(Outcome.NOT_FOUND, "", objective_lower_bound=lower_bound)
    program = CCLProgram(problem)

    def record(index: int, report: SolveReport, iteration_started: float) -> tuple[Matrix, Matrix, Matrix]:
        Q, P, S = program.solution
        entry = IterationRecord(
            index=index,
            objective=report.objective if index > 0 else None,
            complementarity_gap=complementarity_gap(Q, P),
            spectral_radius=spectral_radius(S),
            nmi_max_eigenvalue=nmi_max_eigenvalue(S, Q),
            solver_status=report.status,
            seconds=time.perf_counter() - iteration_started,
        )
        result.history.append(entry)
        if on_iteration is not None:
            on_iteration(entry)
        return Q, P, S

    if should_stop is not None and should_stop():
        return finish(_cancelled(result, 0))
    iteration_started = time.perf_counter()
    report = program.solve_start()
    if not report.usable:
        if report.infeasible:
            result.outcome = Outcome.LMI_INFEASIBLE
            result.message = "The starting LMI (iter_LMI) is infeasible: Algorithm 1 cannot start."
        else:
            result.outcome = Outcome.SOLVER_FAILED
            result.message = _failure("the starting LMI", report)
        return finish(result)
    Q_k, P_k, S_k = record(0, report, iteration_started)
    gains = program.gains()

    k = 0
    while complementarity_gap(Q_k, P_k) > options.tolerance:
        if k >= options.max_iterations:
            result.stop_reason = StopReason.MAX_ITERATIONS
            break
        if should_stop is not None and should_stop():
            return finish(_cancelled(result, k))
        iteration_started = time.perf_counter()
        report = program.solve_step(Q_k, P_k)
        if not report.usable:
            result.iterations = k
            result.outcome = Outcome.SOLVER_FAILED
            result.message = _failure(f"SDP 𝒫_{k}", report)
            result.verification = verify(problem, gains)  # the last iterate the solver did return
            return finish(result)
        k += 1
        Q_k, P_k, S_k = record(k, report, iteration_started)
        gains = program.gains()
        if nmi_holds(S_k, Q_k):
            result.stop_reason = StopReason.NMI
            break
    else:
        result.stop_reason = StopReason.TOLERANCE

    result.iterations = k
    result.verification = verify(problem, gains)
    if result.verification.passed:
        result.outcome = Outcome.FEASIBLE
        result.gains = gains
        result.message = (
            f"Verified gains after {k} iteration(s) (stopped by {result.stop_reason.value}):"
            f" ρ(S) = {result.verification.spectral_radius:.6g}."
        )
    else:
        result.message = (
            f"Algorithm 1 stopped by {result.stop_reason.value} after {k} iteration(s) without"
            f" verified gains: {'; '.join(result.verification.reasons)}."
        )
    return finish(result)


def _cancelled(result: DesignResult, iterations: int) -> DesignResult:
    result.outcome = Outcome.CANCELLED
    result.iterations = iterations
    result.message = f"Cancelled after {iterations} iteration(s)."
    return result


def _failure(what: str, report: SolveReport) -> str:
    detail = f": {report.error}" if report.error else ""
    return f"The solver failed on {what} with status '{report.status}'{detail}."
