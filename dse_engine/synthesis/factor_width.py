"""The scalable certificate: the block-diagonal LMI as a sum of 2n×2n pieces (block factor-width two).

The program is :class:`dse_engine.synthesis.block_program.BlockProgram` with ``cone="factor_width"``
(its docstring has the pieces and why their sum certifies the full LMI), unscaled, for every objective:
one feasibility SDP, a bisection on λ (:func:`fastest_factor_width`, the one bisection of
:mod:`dse_engine.synthesis.bisection`), or the MSE-bound SDP. Gains are recovered as in every block
program: L_i = Q_i⁻¹G_i, M_ij = Q_i⁻¹H_ij, W = I. Each solve's gains are verified independently.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from dse_engine.checks.verification import GainsCheck, Verification, verify_gains
from dse_engine.model.problem import Problem
from dse_engine.synthesis.bisection import Probe, bisect
from dse_engine.synthesis.block_program import BlockProgram, Goal
from dse_engine.synthesis.ladder import Program
from dse_engine.synthesis.solver import Iterate, SolveReport

CERTIFICATE = "factor_width"  # the certificate's name
PROGRAMS: dict[Goal, Program] = {"feasible": Program.FACTOR_WIDTH, "min_variance": Program.FACTOR_WIDTH_MIN_VARIANCE}


@dataclass(frozen=True)
class FactorWidthDesign:
    """One solve of the factor-width program and the independent check of its gains."""

    report: SolveReport
    iterate: Iterate | None  # None when the solve was not usable
    check: GainsCheck | None  # of the gains, at ``rate`` when one was asked for
    rate: float | None
    objective: Goal = "feasible"
    certificate: str = CERTIFICATE

    @property
    def verification(self) -> Verification | None:
        return self.check.verification if self.check is not None else None

    @property
    def verified(self) -> bool:
        return self.check is not None and self.check.passed

    @property
    def program(self) -> Program:
        """The rung of its history row."""
        return PROGRAMS[self.objective]

    @property
    def sdp(self) -> str:
        return "block factor-width-two " + ("min-variance SDP" if self.objective == "min_variance" else "SDP")

    @property
    def message(self) -> str:
        sdp = self.sdp
        at = f" at rate {self.rate:.6g}" if self.rate is not None else ""
        if self.verified:
            rho = self.verification.spectral_radius
            return f"Verified gains from the {sdp}{at}: ρ(S) = {rho:.6g}."
        if self.report.infeasible:
            return (
                f"The {sdp}{at} is infeasible: this sum-of-2n×2n-blocks certificate does"
                " not exist (the full block-diagonal SDP is less conservative)."
            )
        if self.iterate is None:
            detail = f": {self.report.error}" if self.report.error else ""
            return f"The solver failed on the {sdp}{at} with status '{self.report.status}'{detail}."
        return f"No verified gains from the {sdp}{at}: {'; '.join(self.verification.reasons)}."


def design_factor_width(problem: Problem, rate: float | None = None, objective: Goal = "feasible") -> FactorWidthDesign:
    """Solve the factor-width-two SDP once and verify the gains it gives, from the gains alone.

    With ``rate``, the gains must pass :func:`verify` at that rate. ``objective="min_variance"``
    (needs ``problem.noise``) minimises the MSE bound tr(VQ) instead of Σ tr Q_i.
    """
    return _solve(BlockProgram(problem, objective, cone="factor_width", rate=rate), rate)


def _solve(program: BlockProgram, rate: float | None) -> FactorWidthDesign:
    """One solve of ``program`` at ``rate`` (None: plain stability) and the check of its gains at that rate."""
    report = program.solve(rate)
    if not report.usable:
        return FactorWidthDesign(report, None, None, rate, program.goal)
    point = program.iterate()
    return FactorWidthDesign(report, point, verify_gains(program.problem, point.gains, rate), rate, program.goal)


@dataclass(frozen=True)
class FastestDesign:
    """Bisection on the certified rate: the best verified design and every solve tried."""

    best: FactorWidthDesign | None  # the smallest rate certified and re-checked; None if none was
    tried: tuple[FactorWidthDesign, ...]

    @property
    def rate(self) -> float | None:
        return self.best.rate if self.best else None


def fastest_factor_width(
    problem: Problem,
    *,
    floor: float = 0.0,
    tolerance: float = 0.05,
    max_solves: int = 12,
    on_solve: Callable[[FactorWidthDesign], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> FastestDesign:
    """The smallest rate λ the factor-width program certifies, by :func:`~dse_engine.synthesis.bisection.bisect`.

    λ = 1 first: if even plain stability is not certified, nothing is. A rate counts as reached only when
    the solve is usable *and* the recovered gains pass :func:`verify` at it. The program is built once
    (λ² is a parameter). ``on_solve`` sees each
    solve as it ends; ``should_stop`` returning True ends the bisection before the next one.
    """
    program = BlockProgram(problem, cone="factor_width")
    stop = should_stop or (lambda: False)
    tried: list[FactorWidthDesign] = []

    def probe(rate: float) -> Probe:
        tried.append(_solve(program, rate))
        if on_solve is not None:
            on_solve(tried[-1])
        attempt = tried[-1]
        return Probe(rate if attempt.verified else None, attempt.report.usable or attempt.report.infeasible)

    if stop():
        return FastestDesign(None, ())
    top = probe(1.0)
    if top.certified is not None:
        bisect(probe, floor, top.certified, tolerance, max_solves - 1, stop)
    verified = [attempt for attempt in tried if attempt.verified]
    best = min(verified, key=lambda attempt: attempt.rate, default=None)
    return FastestDesign(best, tuple(tried))
