"""Algorithm 1 of the paper: cone complementarity linearization for Theorem 1.

1. Start from a point (Q_0, P_0) of the feasible set 𝓕 of (iter_LMI).
2. While ‖Q_k P_k − I‖ > ε_tol: solve 𝒫_k (iter_opt), k ← k+1, and stop early
   once the NMI (nonlinearMI) holds, i.e. Q_k ≻ 0 and S_kᵀ Q_k S_k − Q_k ≺ 0.

The paper starts from any solution of the LMI (``options.start = "lmi"``). By
default the start is the block-diagonal complementary point when one exists
(see :mod:`dse_engine.block_diagonal`): it lies in 𝓕 with P_0 = Q_0⁻¹, so by
Lemma 1(3) it is a point the iteration converges to, and the loop ends at once.

Whatever stops the loop, the outcome is ``feasible`` only if the final gains
pass :func:`dse_engine.verification.verify`, which looks at the gains alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dse_engine.analysis import analyze
from dse_engine.block_diagonal import BlockDiagonalProgram
from dse_engine.errors import ProblemError
from dse_engine.gains import error_matrix
from dse_engine.matrices import Matrix
from dse_engine.problem import DesignOptions, Limits, Problem
from dse_engine.result import DesignResult, IterationRecord, Outcome, StopReason
from dse_engine.sdp import CCLProgram, Iterate, SolveReport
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
    return bool(np.linalg.eigvalsh((Q + Q.T) / 2)[0] > 0) and nmi_max_eigenvalue(S, Q) < 0


class _Run:
    """Bookkeeping of one design: the result being filled in, the clock, the callbacks."""

    def __init__(self, problem: Problem, on_iteration: IterationCallback | None, should_stop: StopRequest | None):
        self.problem = problem
        self.on_iteration = on_iteration
        self.should_stop = should_stop
        self.started = time.perf_counter()
        self.result = DesignResult(
            outcome=Outcome.NOT_FOUND, message="", objective_lower_bound=2.0 * problem.n_nodes * problem.n_states
        )

    def stop_requested(self) -> bool:
        return self.should_stop is not None and self.should_stop()

    def record(self, index: int, report: SolveReport, point: Iterate, iteration_started: float, program: str) -> Matrix:
        """Append one history row for ``point`` and return its error matrix S."""
        S = error_matrix(self.problem, point.gains)
        entry = IterationRecord(
            index=index,
            program=program,
            objective=None if program == "lmi_start" else report.objective,
            complementarity_gap=complementarity_gap(point.Q, point.P),
            spectral_radius=spectral_radius(S),
            nmi_max_eigenvalue=nmi_max_eigenvalue(S, point.Q),
            solver_status=report.status,
            seconds=time.perf_counter() - iteration_started,
        )
        self.result.history.append(entry)
        if self.on_iteration is not None:
            self.on_iteration(entry)
        return S

    def end(self, outcome: Outcome, message: str) -> DesignResult:
        self.result.outcome = outcome
        self.result.message = message
        self.result.seconds = time.perf_counter() - self.started
        return self.result

    def cancelled(self) -> DesignResult:
        return self.end(Outcome.CANCELLED, f"Cancelled after {self.result.iterations} iteration(s).")

    def conclude(self, point: Iterate, how: str) -> DesignResult:
        """Verify the final gains independently and set the outcome from that alone."""
        verification = verify(self.problem, point.gains)
        self.result.verification = verification
        if verification.passed:
            self.result.gains = point.gains.to_document(self.problem)
            return self.end(Outcome.FEASIBLE, f"Verified gains {how}: ρ(S) = {verification.spectral_radius:.6g}.")
        return self.end(Outcome.NOT_FOUND, f"No verified gains {how}: {'; '.join(verification.reasons)}.")


def design(
    problem: Problem,
    options: DesignOptions | None = None,
    *,
    on_iteration: IterationCallback | None = None,
    should_stop: StopRequest | None = None,
    limits: Limits | None = None,
) -> DesignResult:
    """Design observer gains for ``problem`` and verify them.

    Parameters
    ----------
    problem : Problem
    options : DesignOptions, optional
        Overrides ``problem.options``.
    on_iteration : callable, optional
        Called with each :class:`IterationRecord` as soon as it exists.
    should_stop : callable, optional
        Polled before every SDP; returning True ends the run as ``cancelled``.
    limits : Limits, optional
        Where the full-Q iteration stops being affordable (``lyapunov`` "full" and "auto").

    Returns
    -------
    DesignResult
        Never raises for numerical trouble: solver failures are an outcome.

    Raises
    ------
    ProblemError
        When the options cannot be run on this problem (:meth:`Problem.design_errors`).
    """
    if options is not None:
        problem = problem.with_options(options)
    limits = limits or Limits()
    if errors := problem.design_errors(limits):
        raise ProblemError(errors)
    run = _Run(problem, on_iteration, should_stop)
    analysis = analyze(problem)
    if not analysis.necessary_conditions_hold:
        return run.end(Outcome.NOT_DETECTABLE, analysis.findings[0])
    if run.stop_requested():
        return run.cancelled()
    affordable = problem.n_nodes * problem.n_states <= limits.max_full_stacked_states
    if problem.options.lyapunov == "block_diagonal" or (problem.options.lyapunov == "auto" and not affordable):
        return _design_block_diagonal(run)
    return _algorithm_1(run)


def _design_block_diagonal(run: _Run) -> DesignResult:
    iteration_started = time.perf_counter()
    program = BlockDiagonalProgram(run.problem)
    report = program.solve()
    run.result.start = "block_diagonal"
    if not report.usable:
        if report.infeasible:
            return run.end(
                Outcome.LMI_INFEASIBLE,
                "The block-diagonal LMI is infeasible: no Lyapunov function Σ e_iᵀQ_ie_i exists;"
                " lyapunov = 'full' (Algorithm 1) is less conservative.",
            )
        return run.end(Outcome.SOLVER_FAILED, _failure("the block-diagonal SDP", report))
    point = program.iterate()
    run.record(0, report, point, iteration_started, "block_diagonal")
    return run.conclude(point, "from the block-diagonal SDP")


def _start_point(run: _Run) -> tuple[SolveReport, Iterate | None, CCLProgram | None, str]:
    """Solve for (Q_0, P_0): the report, the point (None on failure), the CCL program if built, a note.

    The full-Q program is only built when the LMI start or an iteration needs it:
    compiling it is the most expensive step for large networks.
    """
    note = ""
    if run.problem.options.start == "block_diagonal":
        block = BlockDiagonalProgram(run.problem)
        report = block.solve()
        if report.usable:
            point = block.iterate()
            # P_0 = Q_0⁻¹ exactly, so the loop would end at once: only a start whose gains verify is worth it.
            if verify(run.problem, point.gains).passed:
                run.result.start = "block_diagonal"
                return report, point, None, note
            note = " (the block-diagonal start's gains did not verify)"
        else:
            note = f" (the block-diagonal start was not available: status '{report.status}')"
    run.result.start = "lmi"
    program = CCLProgram(run.problem)
    report = program.solve_start()
    return report, program.iterate() if report.usable else None, program, note


def _algorithm_1(run: _Run) -> DesignResult:
    problem, options = run.problem, run.problem.options
    iteration_started = time.perf_counter()
    report, point, program, note = _start_point(run)
    if point is None:
        if report.infeasible:
            return run.end(
                Outcome.LMI_INFEASIBLE, f"The starting LMI (iter_LMI) is infeasible: Algorithm 1 cannot start{note}."
            )
        return run.end(Outcome.SOLVER_FAILED, _failure("the starting LMI", report) + note)
    S = run.record(0, report, point, iteration_started, "block_diagonal" if program is None else "lmi_start")

    k = 0
    while complementarity_gap(point.Q, point.P) > options.tolerance:
        if k >= options.max_iterations:
            run.result.stop_reason = StopReason.MAX_ITERATIONS
            break
        if run.stop_requested():
            return run.cancelled()
        iteration_started = time.perf_counter()
        program = program or CCLProgram(problem)
        report = program.solve_step(point.Q, point.P)
        if not report.usable:
            # Report how far the last iterate the solver did return got.
            run.result.verification = verify(problem, point.gains)
            return run.end(Outcome.SOLVER_FAILED, _failure(f"SDP 𝒫_{k}", report) + note)
        k += 1
        run.result.iterations = k
        point = program.iterate()
        S = run.record(k, report, point, iteration_started, "ccl")
        if nmi_holds(S, point.Q):
            run.result.stop_reason = StopReason.NMI
            break
    else:
        run.result.stop_reason = StopReason.TOLERANCE
    start = run.result.start.replace("_", "-")
    if k == 0 and run.result.stop_reason is StopReason.TOLERANCE:
        how = f"at the {start} start, already complementary (‖Q_0 P_0 − I‖ < tolerance; no CCL iteration needed)"
    else:
        how = f"after {k} CCL iteration(s) from the {start} start, stopped by {run.result.stop_reason.value}"
    return run.conclude(point, how + note)


def _failure(what: str, report: SolveReport) -> str:
    detail = f": {report.error}" if report.error else ""
    return f"The solver failed on {what} with status '{report.status}'{detail}"
