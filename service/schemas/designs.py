"""/designs: a design as pipelines poll it, its history, gains, result and simulations.

A design's result is the engine's :class:`~dse_engine.DesignResult`: the detail a poll
returns carries its fields (:data:`ReportedResult`, derived from it, not re-declared),
and ``/result`` returns it whole.
"""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field, create_model

from dse_engine import (
    DesignResult,
    GainsDocument,
    IterationRecord,
    Outcome,
    Problem,
    StochasticOptions,
    StochasticResult,
    Verification,
)
from dse_engine.model.options import delays_messages, loses_messages
from dse_engine.simulation.deterministic import SimulationDocument, Trajectories
from service import links
from service.status import Status
from service.store.records import REPORTED_FIELDS, DesignRecord, RecordedIteration

Matrix = list[list[float]]

# The result's fields that the designs row holds (REPORTED_FIELDS); each may be null while the
# design is unfinished. Read from a DesignRecord by attribute name.
ReportedResult = create_model(
    "ReportedResult",
    __config__=ConfigDict(from_attributes=True),
    **{
        name: (field.annotation | None, Field(None, description=field.description))
        for name, field in DesignResult.model_fields.items()
        if name in REPORTED_FIELDS
    },
)


class Links(BaseModel):
    """Where everything about a design is: each a path of this API."""

    self: str
    problem: str
    result: str
    gains: str = Field(description="The gains as JSON.")
    gains_npz: str = Field(description="The gains as a NumPy .npz download.")
    gains_mat: str = Field(description="The gains as a MATLAB .mat download.")
    history: str
    events: str = Field(description="Progress as server-sent events (text/event-stream).")
    convergence_plot: str
    errors_plot: str
    cancel: str
    simulations: str
    comparisons: str

    @classmethod
    def of(cls, design_id: int) -> Links:
        return cls(**links.design_links(design_id))


class DesignSummary(BaseModel):
    id: int
    status: Status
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

    @classmethod
    def of(cls, design: DesignRecord) -> DesignSummary:
        return cls(
            id=design.id,
            status=design.status,
            outcome=design.outcome,
            has_gains=design.has_gains,
            attempt=design.attempt,
            created_at=design.created_at,
            started_at=design.started_at,
            finished_at=design.finished_at,
            links=Links.of(design.id),
        )


class Iteration(IterationRecord):
    """A history row of the current attempt: which program, its objective, ‖QP − I‖, ρ(S), and when."""

    recorded_at: datetime

    @classmethod
    def of(cls, row: RecordedIteration) -> Iteration:
        return cls(**row.record.model_dump(), recorded_at=row.recorded_at)


class DesignDetail(DesignSummary, ReportedResult):
    """A design as pipelines poll it; the problem is at ``links.problem``, the whole result at ``links.result``."""

    progress: Iteration | None = Field(None, description="The latest history row of the current attempt.")
    cancel_requested: bool
    heartbeat_at: datetime | None = None
    max_attempts: int
    error: str | None = Field(None, description="Why the design failed, or why an earlier attempt of it was run again.")

    @classmethod
    def of(cls, design: DesignRecord, latest: RecordedIteration | None, max_attempts: int) -> DesignDetail:
        """The design, its latest history row and the service's ``max_attempts``; the one mapping of a polled
        design."""
        return cls(
            **dict(DesignSummary.of(design)),
            **dict(ReportedResult.model_validate(design)),
            progress=None if latest is None else Iteration.of(latest),
            cancel_requested=design.cancel_requested,
            heartbeat_at=design.heartbeat_at,
            max_attempts=max_attempts,
            error=design.error,
        )


class StatusEvent(BaseModel):
    """The data of a ``status`` event of ``GET /designs/{id}/events``: the design's status as it changed."""

    id: int
    status: Status
    outcome: Outcome | None
    attempt: int
    has_gains: bool
    cancel_requested: bool
    message: str | None = Field(description="How the run ended, once it has.")
    error: str | None = Field(description="Why the design failed, or why an earlier attempt was run again.")

    @classmethod
    def of(cls, design: DesignRecord) -> StatusEvent:
        return cls(
            id=design.id,
            status=design.status,
            outcome=design.outcome,
            attempt=design.attempt,
            has_gains=design.has_gains,
            cancel_requested=design.cancel_requested,
            message=design.message,
            error=design.error,
        )


class DesignPage(BaseModel):
    items: list[DesignSummary]
    total: int
    limit: int
    offset: int


class History(BaseModel):
    design_id: int
    status: Status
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
        """Noise (given, or the design's own), lost or late messages or several runs ask for Monte Carlo."""
        noisy = self.noise is not None or problem.noise is not None
        lossy = loses_messages(self.link_loss)
        late = delays_messages(self.link_delay)
        return noisy or lossy or late or self.runs > 1


class Simulation(SimulationDocument):
    design_id: int


class StochasticSimulation(StochasticResult):
    design_id: int
    trajectories: Trajectories | None = None
