"""The state one design run shares between the rungs of its plan: what the rungs found so far.

Each rung's action (a function of a stage module, :data:`dse_engine.synthesis.design.STAGE_MODULES`) reads and
updates a :class:`DesignState`; each rung's condition reads it; :func:`dse_engine.design` concludes from it once
the plan is run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dse_engine.checks.verification import GainsCheck
from dse_engine.model.problem import Problem
from dse_engine.synthesis.ccl import CCLProgram
from dse_engine.synthesis.factor_width import FactorWidthDesign
from dse_engine.synthesis.ladder import STAGE_START, DesignLimits, Plan, Rung, Stage
from dse_engine.synthesis.rate import RateSearch
from dse_engine.synthesis.result import DesignResult, Outcome
from dse_engine.synthesis.run import DesignRun
from dse_engine.synthesis.solver import Iterate


@dataclass
class Kept:
    """A design the run would return now: its point, where it came from, its certificate's shape, its check."""

    point: Iterate
    how: str
    lyapunov: str = "block_diagonal"
    check: GainsCheck | None = None


@dataclass
class Start:
    """How the robust start ended: a verified point and its verification, or why there is none."""

    point: Iterate | None
    how: str
    outcome: Outcome | None = None
    message: str = ""
    check: GainsCheck | None = None


@dataclass
class DesignState:
    """What the rungs of one run found so far.

    ``kept``: the design to return (the robust start's, then whatever a later rung improves it to);
    ``start``: how the robust start ended, None while it goes on; ``default``: fastest's plain SDP, returned if
    nothing faster verifies; ``answer``: the result once the run has ended early (cancelled, or a failure
    nothing after can mend), which stops the plan; ``failure``: the result to give if no rung keeps a design.
    """

    run: DesignRun
    plan: Plan
    limits: DesignLimits
    stage: Stage | None = None
    search: RateSearch | None = None
    kept: Kept | None = None
    start: Start | None = None
    target: float = 1.0  # the rate the robust start certifies
    default: Kept | None = None
    min_variance_found: bool = False
    rate: float | None = None  # the rate fastest's kept design certifies
    factor_width: FactorWidthDesign | None = None  # the last factor-width solve that settled
    lmi: CCLProgram | None = None  # Algorithm 1's program once its LMI start is solved
    note: str = ""  # Algorithm 1's note on its start
    answer: DesignResult | None = None
    failure: Callable[[], DesignResult] | None = None
    mse: dict[int, float] = field(default_factory=dict)  # the exact MSE by id of a GainsCheck (min_variance)

    @property
    def problem(self) -> Problem:
        return self.run.problem

    def enter(self, rung: Rung) -> None:
        """``rung`` runs now: the rows it records must be its own (:meth:`DesignRun.record`). A stage entered
        while nothing is kept names the result's start; one entered later improves on the kept design."""
        if rung.stage is not self.stage:
            self.stage = rung.stage
            if rung.stage in STAGE_START and self.kept is None:
                self.run.start = STAGE_START[rung.stage]
        self.run.rung = rung

    def rate_search(self) -> RateSearch:
        """The stage's rate search, made on first use; fastest's makes a dozen solves, every answer verified, so it
        solves with Clarabel's quick settings."""
        if self.search is None:
            quick = self.stage is Stage.FASTEST
            self.search = RateSearch(self.problem, self.run.record, self.run.stop_requested, quick)
        return self.search

    def stopped(self) -> bool:
        """Whether the caller asked to stop; then the run ends as cancelled."""
        if self.run.stop_requested():
            self.answer = self.run.cancelled()
            return True
        return False

    def conclusion(self) -> DesignResult:
        """The result: the early answer, else the kept design (fastest's default instead when faster), else the
        failure of the last rung that ran."""
        if self.answer is not None:
            return self.answer
        kept = self.kept
        if self.default is not None and (kept is None or speed(self, self.default) < speed(self, kept)):
            kept = self.default
        if kept is not None:
            return self.run.conclude(kept.point, kept.how, kept.lyapunov, kept.check)
        if self.failure is None:
            raise AssertionError(f"the plan ran to its end without an answer:\n{self.plan}")
        return self.failure()


def speed(state: DesignState, kept: Kept) -> float:
    """What fastest compares: ρ(S), or with lost messages the exact ρ(T_p) (E‖e(t)‖² decays like ρ(T_p)^t)."""
    check = kept.check
    if not state.problem.loses_messages:
        return check.dynamics.spectral_radius
    radius = check.dynamics.mean_square_radius
    return np.inf if radius is None else radius
