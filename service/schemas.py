"""Request and response models of the API (the tables are in :mod:`service.db.models`)."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from dse_engine import ProblemDocument
from service.db.models import DesignStatus

Matrix = list[list[float]]


class FieldProblem(BaseModel):
    field: str = Field(description="Path into the request, e.g. `nodes[3].C` or `query.limit`.")
    message: str


class ProblemDetail(BaseModel):
    """An RFC 9457 problem document; every 4xx and 5xx response is one."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    instance: str | None = Field(None, description="The request path.")
    errors: list[FieldProblem] | None = Field(None, description="Each invalid field, when any.")


class Links(BaseModel):
    self: str
    gains: str
    history: str
    cancel: str
    simulations: str


class DesignSummary(BaseModel):
    id: int
    status: DesignStatus
    outcome: str | None = Field(
        None,
        description="Once succeeded, the engine's outcome: feasible, not_found, lmi_infeasible,"
        " solver_failed or not_detectable.",
    )
    attempt: int = Field(description="The run number: more than 1 when the design was run again.")
    created_at: datetime
    started_at: datetime | None = Field(None, description="When the current attempt started.")
    finished_at: datetime | None
    links: Links


class Progress(BaseModel):
    """The latest iteration of the current attempt."""

    iteration: int = Field(description="k; 0 is the LMI start.")
    objective: float | None = Field(description="J_k of the SDP solved at this iteration.")
    complementarity_gap: float | None = Field(description="‖Q_k P_k − I‖ (spectral norm).")
    spectral_radius: float | None = Field(description="ρ(S_k) of the current gains.")
    nmi_max_eigenvalue: float | None = Field(description="λ_max(S_kᵀQ_kS_k − Q_k); < 0 once the NMI holds.")
    recorded_at: datetime


class Verification(BaseModel):
    """The engine's independent check of the gains (:func:`dse_engine.verify`).

    Only ``passed``, ``spectral_radius`` and ``reasons`` are guaranteed; the other
    figures follow the engine's verification and are passed through as it reports them.
    """

    model_config = ConfigDict(extra="allow")

    passed: bool
    spectral_radius: float = Field(description="ρ(S) of the error matrix; < 1 when it passed.")
    reasons: list[str] = Field(description="Why it did not pass; empty when it passed.")
    lyapunov_min_eigenvalue: float | None = Field(None, description="λ_min(X) of the Stein solution SᵀXS − X = −I.")
    lyapunov_decrease: float | None = Field(None, description="λ_min(X − SᵀXS); ideally 1, at least 0.5 to pass.")
    lyapunov_rounding_bound: float | None = Field(None, description="Bound on the rounding error of X − SᵀXS.")
    max_row_sum_error: float | None = None
    structure_ok: bool | None = None


class DesignDetail(DesignSummary):
    problem: ProblemDocument
    message: str | None = Field(None, description="The engine's account of how the run ended.")
    stop_reason: str | None = None
    iterations: int | None = Field(None, description="CCL iterations done (so far, while running).")
    seconds: float | None = Field(None, description="Solve time of the finished run.")
    objective_lower_bound: float | None = None
    verification: Verification | None = None
    progress: Progress | None = None
    cancel_requested: bool
    heartbeat_at: datetime | None = None
    max_attempts: int
    error: str | None = Field(None, description="Why the design failed, or why an earlier attempt of it was run again.")


class DesignPage(BaseModel):
    items: list[DesignSummary]
    total: int
    limit: int
    offset: int


class Iteration(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    index: int
    objective: float | None
    complementarity_gap: float | None
    spectral_radius: float | None
    nmi_max_eigenvalue: float | None
    solver_status: str
    seconds: float
    recorded_at: datetime


class History(BaseModel):
    design_id: int
    status: DesignStatus
    attempt: int = Field(description="The attempt the rows belong to (the current one).")
    iterations: list[Iteration]


class EdgeGain(BaseModel):
    source: str
    target: str
    M: Matrix


class GainsDocument(BaseModel):
    design_id: int
    node_ids: list[str]
    W: Matrix
    L: dict[str, Matrix] = Field(description="L_i per node id (n×p_i; n×0 for a relay node).")
    M: list[EdgeGain] = Field(description="M_ij per edge j → i.")
    verification: Verification


class SimulationRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    steps: int = Field(ge=0, description="T: the simulation covers t = 0..T.")
    seed: int | None = Field(0, description="Seed for x(0) and x̂_i(0) when they are not given.")
    x0: list[float] | None = Field(None, description="x(0), n numbers.")
    xhat0: list[float] | Matrix | None = Field(
        None, description="x̂_i(0): one vector for every node, or one row per node."
    )
    input: list[float] | Matrix | None = Field(None, description="u: one vector held constant, or one row per step.")
    trajectories: bool = Field(False, description="Also return x(t) and x̂_i(t).")


class Trajectories(BaseModel):
    steps: int = Field(description="The last step at which the trajectories are trustworthy.")
    x: Matrix
    x_hat: dict[str, Matrix]


class Simulation(BaseModel):
    design_id: int
    steps: int
    error_norms: dict[str, list[float]] = Field(description="‖x(t) − x̂_i(t)‖ per node, t = 0..T.")
    trajectories: Trajectories | None = None
    precision_note: str | None = None


class Mode(BaseModel):
    real: float
    imag: float
    abs: float


class Edge(BaseModel):
    source: str
    target: str


class NodeAnalysis(BaseModel):
    detectable: bool
    essential: bool


class SourceComponent(BaseModel):
    nodes: list[str]
    jointly_detectable: bool
    undetectable_modes: list[Mode]


class Analysis(BaseModel):
    jointly_detectable: bool
    undetectable_modes: list[Mode]
    marginally_jointly_detectable: bool
    strongly_connected: bool
    minimal_strong_digraph: bool
    redundant_edges: list[Edge]
    nodes: dict[str, NodeAnalysis]
    source_components: list[SourceComponent]
    necessary_conditions_hold: bool
    findings: list[str]


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    status: str
    database: str
    workers: int
    workers_alive: int
