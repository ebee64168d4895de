"""Request and response models of the API (the tables are in :mod:`service.db.models`)."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from dse_engine import (
    ComparisonOptions,
    ComparisonResult,
    DesignResult,
    GainsDocument,
    IterationRecord,
    Outcome,
    Problem,
    StochasticOptions,
    StochasticResult,
    StopReason,
    Verification,
)
from dse_engine.checks.quality import Certificate, Performance
from dse_engine.simulation.deterministic import SimulationDocument, Trajectories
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
    problem: str
    result: str
    gains: str
    history: str
    cancel: str
    simulations: str


class DesignSummary(BaseModel):
    id: int
    status: DesignStatus
    outcome: Outcome | None = Field(
        None,
        description="Once succeeded, the engine's outcome: feasible, not_found, lmi_infeasible,"
        " solver_failed or not_detectable.",
    )
    has_gains: bool = Field(description="True exactly when verified gains can be fetched (succeeded and feasible).")
    attempt: int = Field(description="The run number: more than 1 when the design was run again.")
    created_at: datetime
    started_at: datetime | None = Field(None, description="When the current attempt started.")
    finished_at: datetime | None
    links: Links


class Progress(IterationRecord):
    """The latest history row of the current attempt: which program, its objective, ‖QP − I‖, ρ(S)."""

    model_config = ConfigDict(from_attributes=True)
    recorded_at: datetime


class DesignDetail(DesignSummary):
    """A design as pipelines poll it; the problem is at ``links.problem``, the whole result at ``links.result``."""

    message: str | None = Field(None, description="The engine's account of how the run ended.")
    stop_reason: StopReason | None = None
    start: str | None = Field(None, description='Which start Algorithm 1 used: "block_diagonal" or "lmi".')
    iterations: int | None = Field(None, description="CCL iterations done (so far, while running).")
    seconds: float | None = Field(None, description="Solve time of the finished run.")
    objective_lower_bound: float | None = None
    verification: Verification | None = None
    certificate: Certificate | None = None
    performance: Performance | None = None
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


class Iteration(IterationRecord):
    model_config = ConfigDict(from_attributes=True)
    recorded_at: datetime


class History(BaseModel):
    design_id: int
    status: DesignStatus
    attempt: int = Field(description="The attempt the rows belong to (the current one).")
    iterations: list[Iteration]


class DesignGains(GainsDocument):
    """The verified gains of a design and the verification they passed."""

    design_id: int
    verification: Verification


class DesignResultDocument(DesignResult):
    """RESULT.json of a design: exactly what ``dse design`` writes for the same problem."""


class SimulationRequest(StochasticOptions):
    """The noise-free simulation's fields and, for Monte Carlo runs, ``noise``, ``link_loss`` and ``runs``."""

    model_config = ConfigDict(extra="forbid")

    steps: int = Field(ge=0, description="T: the simulation covers t = 0..T.")
    seed: int = Field(0, ge=0, description="Seed of x(0), x̂_i(0) (when not given) and of every noise draw.")
    x0: list[float] | None = Field(None, description="x(0), n numbers.")
    xhat0: list[float] | Matrix | None = Field(
        None, description="x̂_i(0): one vector for every node, or one row per node."
    )
    input: list[float] | Matrix | None = Field(None, description="u: one vector held constant, or one row per step.")
    trajectories: bool = Field(False, description="Also return x(t) and x̂_i(t) (of run 0).")

    def is_stochastic(self, problem: Problem) -> bool:
        """Noise (given, or the design's own), lost messages or several runs ask for Monte Carlo."""
        noisy = self.noise is not None or problem.noise is not None
        lossy = self.link_loss != 0 if isinstance(self.link_loss, float | int) else any(self.link_loss.values())
        return noisy or lossy or self.runs > 1


class Simulation(SimulationDocument):
    design_id: int


class StochasticSimulation(StochasticResult):
    design_id: int
    trajectories: Trajectories | None = None


class ComparisonRequest(ComparisonOptions):
    """Estimators run on identical noise draws: ``design``, ``centralized_kalman``, ``local_kalman``,
    ``kalman_consensus`` and ``design:<id>`` for another stored design of the same problem."""

    model_config = ConfigDict(extra="forbid")


class Comparison(ComparisonResult):
    design_id: int


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    status: str
    database: str
    workers: int
    workers_alive: int
