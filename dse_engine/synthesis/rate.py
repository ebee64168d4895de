"""The rate search: the full block-diagonal program at chosen λ in coordinates that follow its solutions.

The program is :class:`dse_engine.synthesis.block_program.BlockProgram` with the plant scaled by ρ(A);
each solve's Q rescales the coordinates of the next (:func:`node_scalings`) once the scaled Q̃ is worn
out, or after a failure. :meth:`RateSearch.rate_descent` (fastest without loss) halves λ below the best certified
rate with the margin program, which stays well posed however small λ gets; :meth:`RateSearch.continuation` walks λ
down from a feasible ceiling and :meth:`RateSearch.bisect` runs :func:`dse_engine.synthesis.bisection.bisect`,
both with the feasibility program. Every certificate is recomputed from the matrices (:func:`certified_rate`),
never read from the solver.

Why the margin program for fastest: the feasibility program's least Σ tr Q̃_i lies on the boundary of its
feasible set, and Clarabel fails there long before λ reaches what block-diagonal Q can certify (on the paper's
G_b the bisection certified no better than λ = 0.164, its probes at 0.12–0.15 failing); maximising the margin at
λ keeps the solution inside, and the same G_b's descent returns gains certified at λ = 0.016.

With lost messages (options.link_loss) the program certifies a mean-square rate, recomputed by
:func:`~dse_engine.checks.loss.certified_mean_square_rate`; a step's gains are accepted only when they also
pass the exact second-moment test at that loss (:func:`~dse_engine.checks.loss.mean_square_refusal`). Near
the boundary Clarabel rarely proves the lossy LMI infeasible (it fails instead), so there a failed
bisection step counts as an answer: infeasible, not retried.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dse_engine.checks.loss import certified_mean_square_rate, mean_square_refusal
from dse_engine.checks.verification import ErrorDynamics, GainsCheck, certified_rate, error_dynamics, verify_gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.bisection import Probe, bisect, improves
from dse_engine.synthesis.block_program import BlockProgram, Goal
from dse_engine.synthesis.ladder import BELOW_TARGET, Program
from dse_engine.synthesis.run import Step
from dse_engine.synthesis.solver import Iterate, SolveReport


@dataclass(frozen=True)
class Attempt:
    """One way of posing the rate program: the solver, the strictness margin, the rate asked for."""

    solver: str = "CLARABEL"
    margin_scale: float = 1.0  # × options.margin
    rate: float = 1.0
    goal: Goal = "feasible"  # or "margin": the program of the rate descent


def node_scalings(Q: Matrix, problem: Problem) -> list[Matrix] | None:
    """T_i with T_iᵀT_i = Q_i (Cholesky), normalised by the smallest so that every T_i ⪰ I; None when a block
    is too close to singular for that (the coordinates then stay those of the plant)."""
    n = problem.n_states
    blocks = [(Q[i * n : (i + 1) * n, i * n : (i + 1) * n]) for i in range(problem.n_nodes)]
    smallest = min(float(np.linalg.eigvalsh((b + b.T) / 2)[0]) for b in blocks)
    if not smallest > 0:
        return None
    try:
        return [np.linalg.cholesky((b + b.T) / (2 * smallest)).T for b in blocks]
    except np.linalg.LinAlgError:
        return None


# What the bisection does after a numerical failure of the solver, by the rung that failed.
AFTER_FAILURE = {
    Program.RATE_DESCENT: "the next step is half as long (in log λ), in the best Q's coordinates",
    Program.BISECTION: "retried in the best Q's coordinates",
    Program.BISECTION_RETRY: "this λ counts as not reached",
}


def failure_note(program: Program, report: SolveReport) -> str | None:
    """The note of a bisection solve that failed numerically (neither a point nor a proof of infeasibility):
    the bisection probes ever closer to the smallest feasible rate, where such failures are expected."""
    if report.usable or report.infeasible or program not in AFTER_FAILURE:
        return None
    return (
        f"{report.error or 'the solver failed'}: expected as λ approaches the smallest feasible rate, where the"
        f" wanted Q grows ill-conditioned; {AFTER_FAILURE[program]}"
    )


@dataclass(frozen=True)
class RateStep:
    """One solve of the rate program: what was asked, what came back, what the returned Q proves."""

    attempt: Attempt
    report: SolveReport
    point: Iterate | None  # None unless the solve was usable
    certified: float | None  # certified_rate of the point's S and Q, recomputed; None if it does not hold
    dynamics: ErrorDynamics | None = None  # S and ρ(S) of the point's gains


class RateSearch:
    """Solves the rate program at chosen λ, keeping the best certified point and well-scaled coordinates.

    ``record`` gets every solve, failed ones included, as the :class:`~dse_engine.synthesis.run.Step` of its
    history row (its objective the rate asked for). A ``quick`` search solves with Clarabel's quick settings
    (:data:`~dse_engine.synthesis.solver.QUICK_CLARABEL`): fastest's, whose rate search makes a dozen solves.
    """

    CONDITION_LIMIT = 1e4  # rescale the coordinates once the scaled Q̃ is worse conditioned than this

    def __init__(
        self, problem: Problem, record: Callable[[Step], object], stop: Callable[[], bool], quick: bool = False
    ):
        self.problem = problem
        self.quick = quick
        self.record = record
        self.stop = stop
        self.program: BlockProgram | None = None
        self.best: RateStep | None = None
        self.steps: list[RateStep] = []
        self._checks: dict[int, GainsCheck] = {}  # by id of a step in self.steps: each is verified once
        self._refusals: dict[int, str | None] = {}  # the same for the exact mean-square test (lossy problems)

    def try_rate(self, attempt: Attempt, program: Program, rescale: bool = False) -> RateStep:
        """Solve at ``attempt`` as the rung ``program``; ``rescale`` forces coordinates from the best Q so far."""
        if self.program is None or self.program.goal != attempt.goal or (rescale and self.best is not None):
            scalings = node_scalings(self.best.point.Q, self.problem) if self.best is not None else None
            self.program = BlockProgram(self.problem, attempt.goal, scalings=scalings, plant_scaled=True)
        report = self.program.solve(attempt.rate, attempt.margin_scale, attempt.solver, quick=self.quick)
        point = certified = dynamics = None
        if report.usable:
            point = self.program.iterate()
            dynamics = error_dynamics(self.problem, point.gains)
            certified = self.certified(dynamics, point)
            if self.program.blocks.condition() > self.CONDITION_LIMIT:
                self.program = None  # rebuilt in the coordinates of this Q at the next step
        step = RateStep(attempt, report, point, certified, dynamics)
        self.steps.append(step)
        if certified is not None and (self.best is None or certified < self.best.certified):
            self.best = step
        elif not report.usable and self.best is not None:
            self.program = None  # a failure in these coordinates: retry in those of the best Q
        self.record(Step(program, report, attempt.rate, point, dynamics, note=failure_note(program, report)))
        return step

    def certified(self, dynamics: ErrorDynamics, point: Iterate) -> float | None:
        """The rate the point's Q certifies for its gains; mean-square at options.link_loss when messages are lost."""
        if self.problem.loses_messages:
            return certified_mean_square_rate(self.problem, dynamics, point.Q)
        return certified_rate(dynamics.S, point.Q)

    def continuation(self, target: float, ceiling: float, ratio: float = 1.5) -> RateStep | None:
        """Continuation from ``ceiling`` (feasible with zero gains) down to ``target``, λ falling by ``ratio``.

        At a large λ the wanted Q is well conditioned; each certified step
        rescales the coordinates, so the next, smaller λ starts near Q̃ = I.
        A failed step is retried with half the log-step, at most four times.
        """
        current = ceiling
        halvings = 0
        while (self.best is None or self.best.certified > target) and not self.stop():
            base = self.best.certified if self.best is not None else current
            step_ratio = ratio ** (0.5**halvings)
            rate = max(target, base / step_ratio)
            step = self.try_rate(Attempt(rate=rate), Program.CONTINUATION)
            if step.certified is not None and step.certified <= rate * (1 + 1e-6):
                halvings = 0
                continue
            halvings += 1
            if halvings > 4:
                break
            current = base
        return self.best if self.best is not None and self.best.certified <= target else None

    def rate_descent(
        self, floor: float, tolerance: float, max_steps: int, ratio: float = 0.5, goal: float | None = None
    ) -> None:
        """The rate descent: solve the margin program at λ = ``ratio`` × the best certified rate (at λ = 1 first)
        and keep any better certificate; a step that brings none takes the square root of ``ratio`` (half the
        log-step) and the next starts in the best Q's coordinates. Ends after ``max_steps`` solves, once the step
        is within ``tolerance``, or at ``floor`` (no design does better); with a ``goal`` (a required rate), once
        a rate ≤ it is certified, and no step asks below it. Lossless problems only.
        """
        lowest = floor if goal is None else max(floor, goal * BELOW_TARGET)
        for _ in range(max_steps):
            if self.stop() or 1 - ratio < tolerance:
                break
            incumbent = self.best.certified if self.best is not None else None
            if incumbent is not None and incumbent <= floor * (1 + tolerance):
                break
            if incumbent is not None and goal is not None and incumbent <= goal:
                break
            rate = 1.0 if incumbent is None else max(lowest, incumbent * ratio)
            step = self.try_rate(Attempt(rate=rate, goal="margin"), Program.RATE_DESCENT)
            if incumbent is None and step.certified is None:
                break  # not even λ = 1: the caller falls back on the robust start
            if incumbent is not None and not improves(step.certified, incumbent):
                ratio **= 0.5
                self.program = None  # the next step starts in the best Q's coordinates

    def bisect(self, floor: float, tolerance: float, max_steps: int) -> None:
        """Lower the best certified λ by :func:`~dse_engine.synthesis.bisection.bisect` on [floor, best].

        A midpoint's numerical failure is retried once in the best Q's coordinates.
        """
        if self.best is None:
            return
        lossy = self.problem.loses_messages

        def probe(rate: float) -> Probe:
            step = self.try_rate(Attempt(rate=rate), Program.BISECTION)
            if lossy:
                return Probe(step.certified, True)  # a failure near the lossy boundary: infeasible (module docstring)
            if not step.report.usable and not step.report.infeasible and not self.stop():
                step = self.try_rate(Attempt(rate=rate), Program.BISECTION_RETRY)
            return Probe(step.certified, step.report.usable or step.report.infeasible)

        bisect(probe, floor, self.best.certified, tolerance, max_steps, self.stop)

    def check(self, step: RateStep) -> GainsCheck:
        """The verification of a usable step's gains (at plain stability), computed once per step."""
        if id(step) not in self._checks:
            self._checks[id(step)] = verify_gains(self.problem, step.dynamics)
        return self._checks[id(step)]

    def accepts(self, step: RateStep) -> bool:
        """Whether a usable step's gains pass verify() and, with lost messages, the exact mean-square test."""
        if not self.check(step).passed:
            return False
        if id(step) not in self._refusals:
            self._refusals[id(step)] = mean_square_refusal(self.problem, step.dynamics)
        return self._refusals[id(step)] is None

    def best_verified(self, at_most: float = np.inf, fastest: bool = False) -> RateStep | None:
        """The step with the smallest certified rate ≤ ``at_most`` whose gains are accepted (:meth:`accepts`), or None;
        if ``fastest``, of those steps the one with the smallest ρ(S) (which can be far below its certified rate,
        and smaller at a step that certified less).

        Steps are verified lazily, best first, and each at most once (:meth:`check`): verify() solves a
        Stein equation of size N·n_x.
        """
        certified = sorted(
            (s for s in self.steps if s.certified is not None and s.certified <= at_most),
            key=lambda s: (s.dynamics.spectral_radius, s.certified) if fastest else s.certified,
        )
        return next((s for s in certified if self.accepts(s)), None)
