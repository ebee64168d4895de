"""The scalable rungs of the ``auto`` ladder: the block factor-width-two certificate, as rung actions.

From N·n_x = :data:`dse_engine.synthesis.ladder.FACTOR_WIDTH_FROM` on
(:func:`dse_engine.synthesis.ladder.plan` decides), one factor-width SDP (:mod:`dse_engine.synthesis.factor_width`)
costs a fraction of the full block-diagonal SDP (2.6× less at N·n_x = 100, 3.7–10× at 400,
``benchmarks/scalable_benchmark.py``) and grows about linearly with nodes and edges. It is more
conservative, so where it finds no verified gains and the block-diagonal programs are still
affordable (N·n_x ≤ ``limits.max_block_diagonal_stacked_states``) the ladder goes on to them; beyond
that its answer is final, and the outcome says which certificate was tried.

Every objective has its factor-width program: ``feasible`` one SDP, ``fastest`` a bisection
on λ, ``min_variance`` the MSE-bound SDP (with the feasibility SDP after it, so a verified design is still
returned, and said to be).
"""

from __future__ import annotations

from dse_engine.checks.performance import rate_floor
from dse_engine.synthesis.factor_width import CERTIFICATE, FactorWidthDesign, design_factor_width, fastest_factor_width
from dse_engine.synthesis.ladder import Rung
from dse_engine.synthesis.result import DesignResult, Outcome
from dse_engine.synthesis.run import DesignRun, Step
from dse_engine.synthesis.state import DesignState, Kept


def factor_width_sdp(state: DesignState, rung: Rung) -> None:
    """One factor-width SDP (at options.rate when given)."""
    _settle(state, _record(state.run, design_factor_width(state.problem, state.problem.options.rate)))


def factor_width_min_variance(state: DesignState, rung: Rung) -> None:
    """The factor-width min-variance SDP."""
    chosen = design_factor_width(state.problem, state.problem.options.rate, "min_variance")
    _settle(state, _record(state.run, chosen))


def factor_width_fallback(state: DesignState, rung: Rung) -> None:
    """The feasibility SDP after a min-variance SDP that gave no verified gains, so a verified design is still
    returned, and said to be."""
    failure = state.factor_width.message.rstrip(".")
    note = f", as the min-variance program gave none ({failure[0].lower()}{failure[1:]})"
    if state.stopped():
        return
    _settle(state, _record(state.run, design_factor_width(state.problem, state.problem.options.rate)), note)


def factor_width_bisection(state: DesignState, rung: Rung) -> None:
    """Bisection on λ with the factor-width SDP, one row per solve; the smallest verified rate is kept."""
    search = fastest_factor_width(
        state.problem,
        floor=rate_floor(state.problem),
        tolerance=rung.settings["tolerance"],
        max_solves=rung.settings["solves"],
        on_solve=lambda attempt: _record(state.run, attempt),
        should_stop=state.run.stop_requested,
    )
    _settle(state, search.best or (search.tried[-1] if search.tried else None))


def _record(run: DesignRun, attempt: FactorWidthDesign) -> FactorWidthDesign:
    dynamics = attempt.check.dynamics if attempt.check is not None else None
    run.record(Step.solved(attempt.program, attempt.report, attempt.iterate, dynamics))
    return attempt


def _settle(state: DesignState, chosen: FactorWidthDesign | None, note: str = "") -> None:
    """Keep ``chosen`` if verified; else its failure is the design's unless a later rung gives an answer."""
    state.factor_width = chosen
    if state.stopped():
        return
    if chosen is not None and chosen.verified:
        how = f"from the {chosen.sdp}" + (f" at λ = {chosen.rate:.6g}" if chosen.rate else "") + note
        state.kept = Kept(chosen.iterate, how, CERTIFICATE, chosen.check)
    else:
        state.failure = lambda: _failed(state, chosen, note)


def _failed(state: DesignState, chosen: FactorWidthDesign | None, note: str) -> DesignResult:
    """The result when the factor-width answer is final and gives no verified gains."""
    run, problem = state.run, state.problem
    if chosen is None:
        return run.end(Outcome.SOLVER_FAILED, "The block factor-width-two SDP was not solved.")
    if chosen.report.infeasible:
        outcome = Outcome.LMI_INFEASIBLE
    elif chosen.iterate is None:
        outcome = Outcome.SOLVER_FAILED
    else:
        outcome = Outcome.NOT_FOUND
    beyond = (
        f" At N·n_x = {problem.stacked_states} the full block-diagonal SDP is not affordable"
        f" (above {state.limits.max_block_diagonal_stacked_states})."
        if problem.options.lyapunov == "auto"
        else ""
    )
    return run.end(outcome, chosen.message + note + beyond, chosen.verification)
