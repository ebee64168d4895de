"""``design()``: the analysis, then the rungs of :func:`dse_engine.synthesis.ladder.plan`, then the conclusion.

It holds no order of programs: the plan has it. Each rung whose condition holds runs its action, a function of
a stage module of :data:`STAGE_MODULES` (named by the rung, so that :func:`~dse_engine.synthesis.ladder.plan`
imports no solver), on the run's :class:`~dse_engine.synthesis.state.DesignState`; a rung that ends the run
(cancelled, or a failure nothing after can mend) stops the plan. Every feasible result carries a certificate
(re-checked from its Q and gains) and performance figures (:mod:`dse_engine.checks.performance`).
"""

from __future__ import annotations

from collections.abc import Callable

from dse_engine.checks.analysis import analyze
from dse_engine.model.problem import DesignOptions, Problem
from dse_engine.synthesis import algorithm, blue_start, fastest, min_variance, robust_start, scalable
from dse_engine.synthesis.ladder import DesignLimits, Rung, plan
from dse_engine.synthesis.late_messages import for_late_messages
from dse_engine.synthesis.random_delay_design import for_random_delays
from dse_engine.synthesis.result import DesignResult, Outcome
from dse_engine.synthesis.run import DesignRun, IterationCallback, Step, StopRequest
from dse_engine.synthesis.solver import SolveReport
from dse_engine.synthesis.state import DesignState

# The modules whose functions the rungs name ("<module>.<function>").
STAGE_MODULES = {
    "blue_start": blue_start,
    "robust_start": robust_start,
    "fastest": fastest,
    "min_variance": min_variance,
    "algorithm": algorithm,
    "scalable": scalable,
}


def action(rung: Rung) -> Callable[[DesignState, Rung], None]:
    """The function that runs ``rung``."""
    module, name = rung.action.split(".")
    return getattr(STAGE_MODULES[module], name)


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
        Where each program stops being affordable (``lyapunov`` "full", "block_diagonal" and "auto").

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
    if problem.link_delay_laws is not None:  # the design without delays is the delay designs' start
        undelayed = problem.with_options(problem.options.model_copy(update={"link_delay": None}))
        base = design(undelayed, on_iteration=on_iteration, should_stop=should_stop, limits=limits)
        then = for_late_messages if problem.random_delays is None else for_random_delays
        return then(problem, base, on_iteration=on_iteration, should_stop=should_stop)
    ladder = plan(problem, limits=limits)  # raises ProblemError as refusals() says
    run = DesignRun(problem, on_iteration, should_stop)
    analysis = analyze(problem)
    if not analysis.necessary_conditions_hold:
        return run.end(Outcome.NOT_DETECTABLE, analysis.findings[0])
    if run.stop_requested():
        return run.cancelled()
    run.restart_clock()  # the first row's seconds are its own, not the analysis's
    state = DesignState(run, ladder, limits)
    for rung in ladder.rungs:
        if state.answer is not None:
            break
        if rung.action is None or not rung.when(state):
            continue
        state.enter(rung)
        if rung.skipped:
            skip(run, rung)
            continue
        action(rung)(state, rung)
    run.rung = None
    return state.conclusion()


def skip(run: DesignRun, rung: Rung) -> None:
    """The history row of a rung that would run now but is not run: its estimated memory is above the budget."""
    note = f"not run: {rung.skipped}"
    run.record(Step(rung.program, SolveReport("skipped", None, 0.0), None, note=note))
