"""The outcome of a design run, its convergence history, and their JSON form."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import StrEnum
from typing import Any

from dse_engine.gains import Gains
from dse_engine.problem import Problem
from dse_engine.verification import Verification


class Outcome(StrEnum):
    FEASIBLE = "feasible"  # gains found and independently verified
    NOT_FOUND = "not_found"  # Algorithm 1 ran to its end without verified gains
    LMI_INFEASIBLE = "lmi_infeasible"  # the starting LMI (iter_LMI) has no solution
    SOLVER_FAILED = "solver_failed"  # the conic solver failed; ``message`` says how
    NOT_DETECTABLE = "not_detectable"  # no observer of eq. (observer) can exist
    CANCELLED = "cancelled"  # the caller asked to stop


class StopReason(StrEnum):
    TOLERANCE = "tolerance"  # ‖Q_k P_k − I‖ < tolerance
    NMI = "nmi"  # the nonlinear matrix inequality (nonlinearMI) holds with Q_k
    MAX_ITERATIONS = "max_iterations"


@dataclass(frozen=True)
class IterationRecord:
    """One row of the convergence history; index 0 is the start.

    ``program`` names the SDP that produced the row: ``block_diagonal`` (the
    block-diagonal design, objective Σ tr Q_i), ``lmi_start`` (the paper's
    feasibility LMI, no objective), ``ccl`` (a step 𝒫_k, objective J_k);
    ``objective`` is that SDP's own optimal value;
    ``complementarity_gap`` is the spectral norm ‖Q_k P_k − I‖;
    ``nmi_max_eigenvalue`` is λ_max(S_kᵀ Q_k S_k − Q_k), negative once the NMI holds.
    """

    index: int
    objective: float | None
    complementarity_gap: float
    spectral_radius: float
    nmi_max_eigenvalue: float
    solver_status: str
    seconds: float
    program: str = "ccl"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class DesignResult:
    outcome: Outcome
    message: str
    iterations: int = 0
    seconds: float = 0.0
    stop_reason: StopReason | None = None
    start: str | None = None  # which start Algorithm 1 used: "block_diagonal" or "lmi"
    objective_lower_bound: float | None = None
    history: list[IterationRecord] = field(default_factory=list)
    verification: Verification | None = None
    gains: Gains | None = None

    @property
    def feasible(self) -> bool:
        return self.outcome is Outcome.FEASIBLE

    def to_document(self, problem: Problem) -> dict[str, Any]:
        document: dict[str, Any] = {
            "outcome": self.outcome.value,
            "message": self.message,
            "stop_reason": self.stop_reason.value if self.stop_reason else None,
            "start": self.start,
            "iterations": self.iterations,
            "seconds": self.seconds,
            "objective_lower_bound": self.objective_lower_bound,
            "history": [record.to_dict() for record in self.history],
            "verification": self.verification.to_dict() if self.verification else None,
        }
        if self.gains is not None:
            document["gains"] = self.gains.to_document(problem)
        return document
