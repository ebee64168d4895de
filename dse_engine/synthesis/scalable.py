"""The scalable rung of the ``auto`` ladder: the block factor-width-two certificate first.

From N·n_x = :data:`dse_engine.synthesis.ladder.FACTOR_WIDTH_FROM` on
(:func:`dse_engine.synthesis.ladder.plan` decides), one factor-width SDP (:mod:`dse_engine.synthesis.factor_width`)
costs a fraction of the full block-diagonal SDP (2.6× less at N·n_x = 100, 3.7–10× at 400,
``benchmarks/scalable_benchmark.py``) and grows about linearly with nodes and edges. It is more
conservative, so where it finds no verified gains and the block-diagonal programs are still
affordable (N·n_x ≤ ``limits.max_block_diagonal_stacked_states``) the ladder goes on to them; beyond
that its answer is final, and the outcome says which certificate was tried.

Every objective has its factor-width program: ``feasible`` one SDP, ``fastest`` a bisection
on λ, ``min_variance`` the MSE-bound SDP (with the feasibility SDP after it when no
block-diagonal program comes next, so a verified design is still returned, and said to be).
"""

from __future__ import annotations

from dse_engine.checks.performance import rate_floor
from dse_engine.synthesis.factor_width import CERTIFICATE, FactorWidthDesign, design_factor_width, fastest_factor_width
from dse_engine.synthesis.ladder import FACTOR_WIDTH_SOLVES, FACTOR_WIDTH_TOLERANCE, DesignLimits
from dse_engine.synthesis.result import DesignResult, Outcome
from dse_engine.synthesis.run import DesignRun, Step


def design_scalable(run: DesignRun, limits: DesignLimits, final: bool) -> DesignResult | None:
    """The factor-width design, or None when the ladder should go on to the block-diagonal programs.

    ``final``: no block-diagonal program comes after (the plan's only stage), so the answer is the design's.
    """
    problem, options = run.problem, run.problem.options
    run.start = CERTIFICATE

    def record(attempt: FactorWidthDesign) -> None:
        dynamics = attempt.check.dynamics if attempt.check is not None else None
        run.record(Step.solved(attempt.program, attempt.report, attempt.iterate, dynamics))

    note = ""
    if options.objective == "fastest":
        search = fastest_factor_width(
            problem,
            floor=rate_floor(problem),
            tolerance=FACTOR_WIDTH_TOLERANCE,
            max_solves=FACTOR_WIDTH_SOLVES,
            on_solve=record,
            should_stop=run.stop_requested,
        )
        chosen = search.best or (search.tried[-1] if search.tried else None)
    else:
        chosen = design_factor_width(problem, options.rate, options.objective)
        record(chosen)
        if options.objective == "min_variance" and not chosen.verified and final:
            # No block-diagonal program comes after: the feasibility certificate still gives a verified design.
            failure = chosen.message.rstrip(".")
            note = f", as the min-variance program gave none ({failure[0].lower()}{failure[1:]})"
            if not run.stop_requested():
                chosen = design_factor_width(problem, options.rate)
                record(chosen)
    if run.stop_requested():
        return run.cancelled()
    if chosen is not None and chosen.verified:
        how = f"from the {chosen.sdp}" + (f" at λ = {chosen.rate:.6g}" if chosen.rate else "") + note
        return run.conclude(chosen.iterate, how, lyapunov=CERTIFICATE, check=chosen.check)
    if not final:
        return None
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
        f" (above {limits.max_block_diagonal_stacked_states})."
        if problem.options.lyapunov == "auto"
        else ""
    )
    return run.end(outcome, chosen.message + note + beyond, chosen.verification)
