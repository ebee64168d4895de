"""Bookkeeping of one design run: the history rows (one writer, :meth:`DesignRun.record`), the clock, the result."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypedDict

import numpy as np

from dse_engine.checks.loss import mean_square_refusal
from dse_engine.checks.performance import certificate, performance
from dse_engine.checks.quality import Certificate, Performance
from dse_engine.checks.verification import ErrorDynamics, GainsCheck, Verification, error_dynamics, final_check
from dse_engine.model.gains import Gains, GainsDocument
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.model.weights import reweight
from dse_engine.synthesis.ladder import Program, Rung
from dse_engine.synthesis.result import DesignResult, IterationRecord, Outcome, StopReason
from dse_engine.synthesis.solver import Iterate, SolveReport

IterationCallback = Callable[[IterationRecord], None]


class FeasibleFigures(TypedDict):
    """What a verified design adds to its result."""

    gains: GainsDocument
    certificate: Certificate
    performance: Performance


StopRequest = Callable[[], bool]


class PlanDrift(AssertionError):
    """A history row of another program than the running rung's: the execution left its plan (a bug)."""


def complementarity_gap(Q: Matrix, P: Matrix) -> float:
    """‖Q P − I‖ in the spectral norm; zero exactly when P = Q⁻¹."""
    return float(np.linalg.norm(Q @ P - np.eye(Q.shape[0]), 2))


def nmi_max_eigenvalue(S: Matrix, Q: Matrix) -> float:
    """λ_max(SᵀQS − Q); by a Schur complement the NMI holds iff Q ≻ 0 and this is < 0."""
    difference = S.T @ Q @ S - Q
    return float(np.linalg.eigvalsh((difference + difference.T) / 2)[-1])


def nmi_holds(S: Matrix, Q: Matrix) -> bool:
    return bool(np.linalg.eigvalsh((Q + Q.T) / 2)[0] > 0) and nmi_max_eigenvalue(S, Q) < 0


@dataclass(frozen=True)
class Step:
    """One rung's solve as its history row shows it: the program, what the solver said, the point it gave.

    ``objective`` is the row's figure: the SDP's optimal value (:meth:`solved`), or what the program
    reports instead (the rate λ asked of a rate program, nothing for the paper's feasibility LMI).
    ``dynamics`` are the point's S and ρ(S) when already computed (by the verification of its gains);
    ``gains`` stand for a point found without an SDP (the polish), which has no Q.
    ``note`` is the row's note: why its status is expected.
    """

    program: Program
    report: SolveReport
    objective: float | None
    point: Iterate | None = None
    dynamics: ErrorDynamics | None = None
    gains: Gains | None = None
    note: str | None = None

    @classmethod
    def solved(
        cls, program: Program, report: SolveReport, point: Iterate | None, dynamics: ErrorDynamics | None = None
    ) -> Step:
        return cls(program, report, report.objective, point, dynamics)


class DesignRun:
    """Bookkeeping of one design: the history, the clock, the callbacks, and the result built once at the end.

    The stages set :attr:`start`, :attr:`iterations` and :attr:`stop_reason` as they go; the result is made
    by :meth:`end` (or :meth:`conclude`, which verifies the final gains first) and by nothing else.
    """

    def __init__(self, problem: Problem, on_iteration: IterationCallback | None, should_stop: StopRequest | None):
        self.problem = problem
        self.on_iteration = on_iteration
        self.should_stop = should_stop
        self.started = time.perf_counter()
        self.history: list[IterationRecord] = []
        self.start: str | None = None  # which start Algorithm 1 (or the stage) used
        self.iterations = 0  # CCL iterations after the start
        self.stop_reason: StopReason | None = None
        self.rung: Rung | None = None  # the rung of the plan running now: the rows it records must be its own
        self._step_started = self.started  # the clock of the step being recorded: the one place rows are timed

    def stop_requested(self) -> bool:
        return self.should_stop is not None and self.should_stop()

    def restart_clock(self) -> None:
        """The next step starts now (after work that is no step's, such as the analysis)."""
        self._step_started = time.perf_counter()

    def record(self, step: Step) -> ErrorDynamics | None:
        """Append the history row of ``step``, timed from the end of the previous row; return the point's S, ρ(S).

        A failed solve has no point: its gap, ρ and NMI figures are null.

        Raises
        ------
        PlanDrift
            When the row's program is not one the running rung records (:meth:`Rung.writes`).
        """
        if self.rung is not None and not self.rung.writes(step.program):
            raise PlanDrift(f"rung {self.rung.program.value} recorded a row of {step.program.value}")
        point, dynamics = step.point, step.dynamics
        gains = point.gains if point is not None else step.gains
        if dynamics is None and gains is not None:
            dynamics = error_dynamics(self.problem, gains)
        entry = IterationRecord(
            index=len(self.history),
            program=step.program.value,
            objective=step.objective,
            complementarity_gap=complementarity_gap(point.Q, point.P) if point is not None else None,
            spectral_radius=dynamics.spectral_radius if dynamics is not None else None,
            nmi_max_eigenvalue=nmi_max_eigenvalue(dynamics.S, point.Q) if point is not None else None,
            solver_status=step.report.status,
            seconds=time.perf_counter() - self._step_started,
            note=step.note,
        )
        self.history.append(entry)
        if self.on_iteration is not None:
            self.on_iteration(entry)
        self._step_started = time.perf_counter()
        return dynamics

    def end(
        self,
        outcome: Outcome,
        message: str,
        verification: Verification | None = None,
        feasible: FeasibleFigures | None = None,
    ) -> DesignResult:
        """The result: how the run ended, its history, the last verification and, when feasible, its figures."""
        if self.problem.sampling is not None:
            h = self.problem.sample_period
            message += f" Designed on the zero-order-hold sampling of the continuous-time plant, h = {h:g}."
        return DesignResult(
            outcome=outcome,
            message=message,
            iterations=self.iterations,
            seconds=time.perf_counter() - self.started,
            stop_reason=self.stop_reason,
            start=self.start,
            objective_lower_bound=2.0 * self.problem.stacked_states,
            history=list(self.history),
            verification=verification,
            **(feasible or {}),
        )

    def cancelled(self) -> DesignResult:
        return self.end(Outcome.CANCELLED, f"Cancelled after {self.iterations} iteration(s).")

    def conclude(
        self, point: Iterate, how: str, lyapunov: str = "block_diagonal", check: GainsCheck | None = None
    ) -> DesignResult:
        """Verify the final gains independently and set the outcome from that alone.

        ``check`` is the verification of ``point.gains`` if the design has done it (at any rate): it is
        used, not repeated (:func:`~dse_engine.checks.verification.final_check`). A verified design also gets its
        certificate (the bounds ``point.Q`` proves, recomputed) and its performance figures: the exact test,
        the certificate and the performance all read the one Evaluation of the final gains (``check.dynamics``),
        so each figure is computed once.
        """
        # The consensus weights asked for; S, and so every check below, is the same for each choice.
        point = Iterate(point.Q, point.P, reweight(self.problem, point.gains, self.problem.options.weights))
        check = final_check(self.problem, point.gains, check)
        verification = check.verification
        if not verification.passed:
            reasons = "; ".join(verification.reasons)
            return self.end(Outcome.NOT_FOUND, f"No verified gains {how}: {reasons}.", verification)
        evaluation = check.dynamics  # what the checks below and the figures read, each computed once
        # the exact test the outcome rests on: performance reports the same ρ(T_p)
        if (lossy := mean_square_refusal(self.problem, evaluation)) is not None:
            return self.end(Outcome.NOT_FOUND, f"The gains {how} verify without loss, but {lossy}.", verification)
        proof, notes = certificate(self.problem, evaluation, point.Q, lyapunov)
        # What is proven first (the independent check, then the bounds Q gives), then what is not.
        message = (
            f"Verified gains {how}: ρ(S) = {verification.spectral_radius:.6g} < 1, and a Lyapunov matrix of S"
            " proves stability (independent check)."
        )
        if self.problem.loses_messages:
            test = "Markov jump system's second-moment" if self.problem.bursty_loss else "second-moment"
            message += f" The exact {test} test proves them mean-square stable at options.link_loss."
        bounds = []
        if proof.rate_bound is not None:
            bounds.append(f"the decay rate λ = {proof.rate_bound:.8g}")
        if proof.mse_bound is not None:
            bounds.append(f"MSE ≤ {proof.mse_bound:.6g}")
        if proof.mean_square_rate is not None:
            bounds.append(f"the mean-square decay rate λ = {proof.mean_square_rate:.8g} at options.link_loss")
        if bounds:
            message += " The design's Q certifies " + " and ".join(bounds) + "."
        message += "".join(f" {note[0].upper()}{note[1:]}." for note in notes)
        return self.end(
            Outcome.FEASIBLE,
            message,
            verification,
            {
                "gains": point.gains.to_document(self.problem),
                "certificate": proof,
                "performance": performance(self.problem, evaluation),
            },
        )
