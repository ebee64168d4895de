"""The outcome of a design run and its convergence history: the RESULT.json model.

:class:`DesignResult` is the wire format itself: ``result.model_dump(mode="json")``
is what ``dse design -o`` writes, what ``GET /designs/{id}/result`` returns and what
the service stores; ``DesignResult.model_validate`` reads any of them back.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from dse_engine.checks.quality import Certificate, Performance
from dse_engine.checks.verification import Verification
from dse_engine.model.gains import Gains, GainsDocument
from dse_engine.model.problem import Problem
from dse_engine.synthesis.outcomes import Outcome, StopReason


class IterationRecord(BaseModel):
    """One row of the convergence history; index 0 is the start.

    ``program`` names the SDP that produced the row: ``block_diagonal`` (the
    block-diagonal design, objective Σ tr Q_i), ``lmi_start`` (the paper's
    feasibility LMI, no objective), ``ccl`` (a step 𝒫_k, objective J_k);
    ``objective`` is that SDP's own optimal value;
    ``complementarity_gap`` is the spectral norm ‖Q_k P_k − I‖;
    ``nmi_max_eigenvalue`` is λ_max(S_kᵀ Q_k S_k − Q_k), negative once the NMI holds;
    ``note`` says why a status that looks like trouble is expected (a rate search's solver failure
    near the feasibility boundary, a polish round not yet certified); null on ordinary rows.
    The figures are nullable because a database may store NaN as NULL.
    """

    model_config = ConfigDict(frozen=True)

    index: int = Field(description="k; 0 is the start.")
    program: str = Field("ccl", description="The SDP of this row: block_diagonal, lmi_start, ccl, ….")
    objective: float | None = Field(description="That SDP's optimal value (J_k for ccl); null for lmi_start.")
    complementarity_gap: float | None = Field(description="‖Q_k P_k − I‖ (spectral norm).")
    spectral_radius: float | None = Field(description="ρ(S_k) of this row's gains.")
    nmi_max_eigenvalue: float | None = Field(description="λ_max(S_kᵀQ_kS_k − Q_k); < 0 once the NMI holds.")
    solver_status: str
    seconds: float
    note: str | None = Field(None, description="Why this row's status is expected, where that needs saying.")

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


class DesignResult(BaseModel):
    """How a design ended, its history, its independent verification and, when feasible, its gains."""

    outcome: Outcome
    message: str = Field("", description="How the run ended, in a sentence.")
    iterations: int = Field(0, description="CCL iterations after the start.")
    seconds: float = 0.0
    stop_reason: StopReason | None = None
    start: str | None = Field(None, description='Which start Algorithm 1 used: "block_diagonal" or "lmi".')
    objective_lower_bound: float | None = Field(None, description="2N·n_x, the bound J_k approaches (Lemma 1).")
    history: list[IterationRecord] = Field(default_factory=list)
    verification: Verification | None = None
    certificate: Certificate | None = None
    performance: Performance | None = None
    gains: GainsDocument | None = Field(None, description="The verified gains; present only when feasible.")

    @property
    def feasible(self) -> bool:
        return self.outcome is Outcome.FEASIBLE

    def numeric_gains(self, problem: Problem) -> Gains | None:
        """The gains as arrays, checked against ``problem``."""
        return None if self.gains is None else self.gains.to_gains(problem)

    def to_document(self) -> dict[str, Any]:
        """RESULT.json as a dict."""
        return self.model_dump(mode="json")
