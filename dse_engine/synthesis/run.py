"""Bookkeeping of one design run: the result being filled in, the clock, the callbacks, the history rows."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dse_engine.checks.performance import certificate, performance
from dse_engine.checks.verification import ErrorDynamics, GainsCheck, error_dynamics, final_check
from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.model.weights import reweight
from dse_engine.synthesis.rate import RateStep
from dse_engine.synthesis.result import DesignResult, IterationRecord, Outcome
from dse_engine.synthesis.sdp import Iterate, SolveReport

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


class DesignRun:
    """Bookkeeping of one design: the result being filled in, the clock, the callbacks."""

    def __init__(self, problem: Problem, on_iteration: IterationCallback | None, should_stop: StopRequest | None):
        self.problem = problem
        self.on_iteration = on_iteration
        self.should_stop = should_stop
        self.started = time.perf_counter()
        self.result = DesignResult(
            outcome=Outcome.NOT_FOUND, message="", objective_lower_bound=2.0 * problem.stacked_states
        )

    def stop_requested(self) -> bool:
        return self.should_stop is not None and self.should_stop()

    def record(
        self,
        index: int,
        report: SolveReport,
        point: Iterate | None,
        iteration_started: float,
        program: str,
        dynamics: ErrorDynamics | None = None,
    ) -> Matrix | None:
        """Append one history row for ``point`` (None for a failed solve: null figures) and return its S.

        ``dynamics``: the point's S and ρ(S) if already computed (by the verification of its gains).
        """
        objective = None if program == "lmi_start" else report.objective
        return self._append(index, program, objective, report, point, iteration_started, dynamics=dynamics)

    def record_rate(self, program: str, step: RateStep, started: float) -> None:
        """A row for one solve of a rate program; its ``objective`` is the rate λ asked for.

        A failed solve returns no point: its gap, ρ and NMI figures are null.
        """
        self._append(
            len(self.result.history),
            program,
            step.attempt.rate,
            step.report,
            step.point,
            started,
            dynamics=step.dynamics,
        )

    def record_gains(self, program: str, gains: Gains, Q: Matrix | None, objective: float, started: float) -> None:
        """A row for gains found without an SDP (the polish); ``Q`` is their certificate, if any."""
        point = Iterate(Q=Q, P=np.linalg.inv(Q), gains=gains) if Q is not None else None
        report = SolveReport("optimal" if Q is not None else "uncertified", objective, time.perf_counter() - started)
        self._append(len(self.result.history), program, objective, report, point, started, gains=gains)

    def _append(
        self,
        index,
        program,
        objective,
        report,
        point,
        started,
        gains: Gains | None = None,
        dynamics: ErrorDynamics | None = None,
    ) -> Matrix | None:
        if dynamics is None and (point or gains):
            dynamics = error_dynamics(self.problem, point.gains if point is not None else gains)
        S = dynamics.S if dynamics is not None else None
        entry = IterationRecord(
            index=index,
            program=program,
            objective=objective,
            complementarity_gap=complementarity_gap(point.Q, point.P) if point is not None else None,
            spectral_radius=dynamics.spectral_radius if dynamics is not None else None,
            nmi_max_eigenvalue=nmi_max_eigenvalue(S, point.Q) if point is not None else None,
            solver_status=report.status,
            seconds=time.perf_counter() - started,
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

    def conclude(
        self, point: Iterate, how: str, lyapunov: str = "block_diagonal", check: GainsCheck | None = None
    ) -> DesignResult:
        """Verify the final gains independently and set the outcome from that alone.

        ``check`` is the verification of ``point.gains`` if the design has done it (at any rate): it is
        used, not repeated (:func:`~dse_engine.checks.verification.final_check`). A verified design also gets its
        certificate (the bounds ``point.Q`` proves, recomputed) and its performance figures, both from
        the S and ρ(S) of that verification.
        """
        # The consensus weights asked for; S, and so every check below, is the same for each choice.
        point = Iterate(point.Q, point.P, reweight(self.problem, point.gains, self.problem.options.weights))
        check = final_check(self.problem, point.gains, check)
        verification = check.verification
        self.result.verification = verification
        if not verification.passed:
            return self.end(Outcome.NOT_FOUND, f"No verified gains {how}: {'; '.join(verification.reasons)}.")
        self.result.gains = point.gains.to_document(self.problem)
        proof, notes = certificate(self.problem, point.gains, point.Q, lyapunov, check.S)
        self.result.certificate = proof
        self.result.performance = performance(self.problem, point.gains, check.dynamics)
        message = f"Verified gains {how}: ρ(S) = {verification.spectral_radius:.6g}"
        if proof.rate_bound is not None:
            message += f", certified rate λ = {proof.rate_bound:.8g}"
        if proof.mse_bound is not None:
            message += f", certified MSE ≤ {proof.mse_bound:.6g}"
        if notes:
            message += " (" + "; ".join(notes) + ")"
        return self.end(Outcome.FEASIBLE, message + ".")
