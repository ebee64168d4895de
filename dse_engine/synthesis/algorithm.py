"""Algorithm 1 of the paper: cone complementarity linearization for Theorem 1.

1. Start from a point (Q_0, P_0) of the feasible set 𝓕 of (iter_LMI).
2. While ‖Q_k P_k − I‖ > ε_tol: solve 𝒫_k (iter_opt), k ← k+1, and stop early
   once the NMI (nonlinearMI) holds, i.e. Q_k ≻ 0 and S_kᵀ Q_k S_k − Q_k ≺ 0.

The paper starts from any solution of the LMI (``options.start = "lmi"``). By
default the start is the block-diagonal complementary point when one exists
(see :mod:`dse_engine.synthesis.blocks`): it lies in 𝓕 with P_0 = Q_0⁻¹, so by
Lemma 1(3) it is a point the iteration converges to, and the loop ends at once.

Whatever stops the loop, the outcome is ``feasible`` only if the final gains
pass :func:`dse_engine.checks.verification.verify`, which looks at the gains alone.

:func:`design` runs the stages of :func:`dse_engine.synthesis.ladder.plan` in order: ``fastest``
and ``min_variance`` (and any required ``options.rate``) use the block-diagonal
programs of :mod:`dse_engine.synthesis.objectives`; ``feasible`` runs Algorithm 1 where
the full Q is affordable and the block-diagonal design otherwise; large networks
start with the factor-width certificate (:mod:`dse_engine.synthesis.scalable`). Every
feasible result carries a certificate (re-checked from its Q and gains) and
performance figures (:mod:`dse_engine.checks.performance`).
"""

from __future__ import annotations

from dse_engine.checks.analysis import analyze
from dse_engine.checks.verification import GainsCheck, verify
from dse_engine.model.problem import DesignOptions, Problem
from dse_engine.synthesis.ccl import CCLProgram
from dse_engine.synthesis.ladder import DesignLimits, Plan, Program, Stage, plan
from dse_engine.synthesis.objectives import (
    design_fastest,
    design_feasible,
    design_min_variance,
    new_search,
    robust_start,
)
from dse_engine.synthesis.result import DesignResult, Outcome, StopReason
from dse_engine.synthesis.run import (
    DesignRun,
    IterationCallback,
    Step,
    StopRequest,
    complementarity_gap,
    nmi_holds,
)
from dse_engine.synthesis.scalable import design_scalable
from dse_engine.synthesis.solver import Iterate, SolveReport


def design(
    problem: Problem,
    options: DesignOptions | None = None,
    *,
    on_iteration: IterationCallback | None = None,
    should_stop: StopRequest | None = None,
    limits: DesignLimits | None = None,
) -> DesignResult:
    """Design observer gains for ``problem`` and verify them.

    Parameters
    ----------
    problem : Problem
    options : DesignOptions, optional
        Overrides ``problem.options``.
    on_iteration : callable, optional
        Called with each :class:`IterationRecord` as soon as it exists.
    should_stop : callable, optional
        Polled before every SDP; returning True ends the run as ``cancelled``.
    limits : DesignLimits, optional
        Where the full-Q iteration stops being affordable (``lyapunov`` "full" and "auto").

    Returns
    -------
    DesignResult
        Never raises for numerical trouble: solver failures are an outcome.

    Raises
    ------
    ProblemError
        When the options cannot be run on this problem (:func:`~dse_engine.synthesis.ladder.refusals`).
    """
    if options is not None:
        problem = problem.with_options(options)
    limits = limits or DesignLimits()
    ladder = plan(problem, limits=limits)  # raises ProblemError as refusals() says
    run = DesignRun(problem, on_iteration, should_stop)
    analysis = analyze(problem)
    if not analysis.necessary_conditions_hold:
        return run.end(Outcome.NOT_DETECTABLE, analysis.findings[0])
    if run.stop_requested():
        return run.cancelled()
    run.restart_clock()  # the first row's seconds are its own, not the analysis's
    for stage in ladder.stages:
        if (answer := _run_stage(stage, run, ladder, limits)) is not None:
            return answer
    raise AssertionError(f"the last stage of the plan gave no answer:\n{ladder}")


def _run_stage(stage: Stage, run: DesignRun, ladder: Plan, limits: DesignLimits) -> DesignResult | None:
    """The answer of one stage of the plan, or None when the plan goes on to the next."""
    if stage is Stage.FACTOR_WIDTH:
        return design_scalable(run, limits, final=ladder.factor_width_final)
    if stage is Stage.FASTEST:
        return design_fastest(
            run, with_polish=ladder.has(Program.POLISH), with_default=ladder.has(Program.BLOCK_DIAGONAL)
        )
    if stage is Stage.MIN_VARIANCE:
        return design_min_variance(run, with_descent=ladder.has(Program.MIN_VARIANCE_DESCENT))
    if stage is Stage.FEASIBLE:
        return design_feasible(run)
    return _algorithm_1(run, block_diagonal_start=ladder.has(Program.BLOCK_DIAGONAL))


def _start_point(
    run: DesignRun, block_diagonal_start: bool
) -> tuple[SolveReport, Iterate | None, CCLProgram | None, str, GainsCheck | None]:
    """Solve for (Q_0, P_0): the report, the point (None on failure), the CCL program if built, a note, and
    the verification of the point's gains if the start has done it.

    The full-Q program is only built when the LMI start or an iteration needs it:
    compiling it is the most expensive step for large networks.
    """
    note = ""
    if block_diagonal_start:
        # P_0 = Q_0⁻¹ exactly, so the loop would end at once: only a start whose gains verify is worth it.
        start = robust_start(run, new_search(run))
        if start.point is not None:
            run.start = "block_diagonal"
            last = run.history[-1]  # robust_start has recorded its solves
            report = SolveReport(last.solver_status, last.objective, last.seconds)
            note = "" if start.how == "from the block-diagonal SDP" else f" ({start.how})"
            return report, start.point, None, note, start.check
        if start.outcome is Outcome.CANCELLED:
            return SolveReport("cancelled", None, 0.0), None, None, "", None
        note = f" (no block-diagonal start: {start.message})"
    run.start = "lmi"
    program = CCLProgram(run.problem)
    report = program.solve_start()
    return report, program.iterate() if report.usable else None, program, note, None


def _algorithm_1(run: DesignRun, block_diagonal_start: bool) -> DesignResult:
    problem, options = run.problem, run.problem.options
    report, point, program, note, start_check = _start_point(run, block_diagonal_start)
    if report.status == "cancelled":
        return run.cancelled()
    if point is None:
        if report.infeasible:
            return run.end(
                Outcome.LMI_INFEASIBLE, f"The starting LMI (iter_LMI) is infeasible: Algorithm 1 cannot start{note}."
            )
        return run.end(Outcome.SOLVER_FAILED, _failure("the starting LMI", report) + note)
    if program is not None:
        run.record(Step(Program.LMI_START, report, None, point))  # a feasibility LMI: no objective

    k = 0
    while complementarity_gap(point.Q, point.P) > options.tolerance:
        if k >= options.max_iterations:
            run.stop_reason = StopReason.MAX_ITERATIONS
            break
        if run.stop_requested():
            return run.cancelled()
        program = program or CCLProgram(problem)
        report = program.solve_step(point.Q, point.P)
        if not report.usable:
            # Report how far the last iterate the solver did return got.
            last = verify(problem, point.gains)
            return run.end(Outcome.SOLVER_FAILED, _failure(f"SDP 𝒫_{k}", report) + note, last)
        k += 1
        run.iterations = k
        point = program.iterate()
        dynamics = run.record(Step.solved(Program.CCL, report, point))
        if nmi_holds(dynamics.S, point.Q):
            run.stop_reason = StopReason.NMI
            break
    else:
        run.stop_reason = StopReason.TOLERANCE
    start = run.start.replace("_", "-")
    if k == 0 and run.stop_reason is StopReason.TOLERANCE:
        how = f"at the {start} start, already complementary (‖Q_0 P_0 − I‖ < tolerance; no CCL iteration needed)"
    else:
        how = f"after {k} CCL iteration(s) from the {start} start, stopped by {run.stop_reason.value}"
    check = start_check if k == 0 else None  # the start's gains are final: already verified
    return run.conclude(point, how + note, "block_diagonal" if program is None else "full", check)


def _failure(what: str, report: SolveReport) -> str:
    """What failed, the solver's reason, and what the user can change (the history lists what dse tried)."""
    detail = f" ({report.error})" if report.error else ""
    return (
        f"The solver (Clarabel) failed on {what} with status '{report.status}'{detail}. dse tried the formulations"
        " listed in the history; you can try the other options.start, scale A and C to moderate magnitudes, or"
        " strengthen sensing or connectivity so that the problem is better conditioned"
    )
