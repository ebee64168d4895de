"""The robust start: the rung actions that find a first verified block-diagonal point.

The plan (:data:`dse_engine.synthesis.ladder.ROBUST_START`) orders them: the block-diagonal SDP as it always
was (λ = 1, unscaled; its verified gains accepted), unless the target is below 1 or the stage needs a rate
program anyway; then the rate program scaled by ρ(A) at λ = target·(1 − 10⁻³), a rate slightly below the target
(at exactly 1 the wanted Q sits on the boundary); continuation from λ = 1.1·ρ(A) down to that λ, the coordinates
rescaled by each step's Q (see :class:`dse_engine.synthesis.blocks.BlockVariables`); the same λ with a 100×
smaller margin, in the best coordinates found; SCS instead of Clarabel, its answer verified like any other. Each
runs while no earlier one gave gains that verify and whose Q certifies a rate λ ≤ the target (1, or
options.rate). All of them rest on the block program of :mod:`dse_engine.synthesis.block_program`, searched over
λ by :mod:`dse_engine.synthesis.rate`; every solve is a history row.

Lost messages (options.link_loss): every program is its lossy variant (the mean-square LMI of
:mod:`dse_engine.synthesis.block_program`), λ is a certified mean-square rate, and gains are accepted only
when they also pass the exact second-moment test at that loss (:meth:`RateSearch.accepts`). After them the
default design without loss is a candidate; with bursty loss, where no gains are yet accepted, the mode-coupled
program of :mod:`dse_engine.synthesis.markov_program`, accepted by the exact Markov test alone.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dse_engine.checks.loss import loss_floor, mean_square_refusal
from dse_engine.checks.performance import rate_floor
from dse_engine.checks.verification import GainsCheck, spectral_radius, verify_gains
from dse_engine.model.problem import Problem
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.ladder import BELOW_TARGET, ROBUST_START, Program, Rung
from dse_engine.synthesis.markov_program import MarkovProgram
from dse_engine.synthesis.rate import Attempt, RateSearch
from dse_engine.synthesis.result import DesignResult, Outcome
from dse_engine.synthesis.run import DesignRun, Step
from dse_engine.synthesis.solver import Iterate, SolveReport
from dse_engine.synthesis.state import DesignState, Kept, Start

PLAIN_HOW = "from the block-diagonal SDP"


def plain_design(run: DesignRun) -> tuple[SolveReport, Iterate | None, GainsCheck | None]:
    """The block-diagonal SDP as it always was (λ = 1, unscaled), recorded: its report, point and the point's check."""
    program = BlockProgram(run.problem)
    report = program.solve()
    point = program.iterate() if report.usable else None
    check = verify_gains(run.problem, point.gains) if point is not None else None
    run.record(Step.solved(Program.BLOCK_DIAGONAL, report, point, check.dynamics if check else None))
    return report, point, check


def plain_sdp(state: DesignState, rung: Rung) -> None:
    """The plain SDP: its verified (and, with lost messages, mean-square stable) gains start the design; an
    infeasible LMI ends the robust start."""
    state.target, problem = rung.settings["target"], state.problem
    state.failure = lambda: failed(state)
    report, point, check = plain_design(state.run)
    if check is not None and check.passed and mean_square_refusal(problem, check.dynamics) is None:
        _accept(state, Start(point, PLAIN_HOW, check=check))
    elif report.infeasible:
        state.start = Start(None, "", Outcome.LMI_INFEASIBLE, _infeasible_message(state, None))


def rate_retry(state: DesignState, rung: Rung) -> None:
    """The rate program at λ slightly below the target."""
    _retry(state, rung, lambda search, goal: search.try_rate(Attempt(rate=goal), Program.RATE_RETRY))


def continuation(state: DesignState, rung: Rung) -> None:
    """Continuation from λ = 1.1·max(1, ρ(A)) down to that λ."""
    ceiling = 1.1 * max(1.0, spectral_radius(state.problem.A))
    _retry(state, rung, lambda search, goal: search.continuation(goal, ceiling))


def margin_retry(state: DesignState, rung: Rung) -> None:
    """The same λ with a 100× smaller margin, in the best coordinates found."""
    attempt = Attempt(rate=state.target * BELOW_TARGET, margin_scale=0.01)
    _retry(state, rung, lambda search, goal: search.try_rate(attempt, Program.MARGIN_RETRY, True))


def scs_retry(state: DesignState, rung: Rung) -> None:
    """The same λ with SCS."""
    _retry(state, rung, lambda search, goal: search.try_rate(Attempt(solver="SCS", rate=goal), Program.SCS_RETRY, True))


def _retry(state: DesignState, rung: Rung, attempt) -> None:
    """One rate-program rung of the robust start; its best verified step certifying the target starts the design."""
    state.target = target = rung.settings["target"]
    state.failure = lambda: failed(state)
    if state.stopped():
        return
    search = state.rate_search()
    attempt(search, target * BELOW_TARGET)
    step = search.best_verified(at_most=target)
    if step is not None:
        how = f"from the rate program (λ = {step.attempt.rate:.6g}) after {rung.program.replace('_', ' ')}"
        _accept(state, Start(step.point, how, check=search.check(step)))


def required_rate_descent(state: DesignState, rung: Rung) -> None:
    """fastest's rate descent toward options.rate, from the best point the robust start certified; its verified
    design of the least certified rate ≤ options.rate starts the design."""
    state.target = target = rung.settings["target"]
    state.failure = lambda: failed(state)
    if state.stopped():
        return
    search = state.rate_search()
    search.rate_descent(rate_floor(state.problem), rung.settings["tolerance"], rung.settings["steps"], goal=target)
    step = search.best_verified(at_most=target)
    if step is not None:
        how = f"from the rate descent (λ = {step.attempt.rate:.6g}), which certified options.rate"
        _accept(state, Start(step.point, how, check=search.check(step)))


def lossless_default(state: DesignState, rung: Rung) -> None:
    """The default design's SDP without loss as a candidate at options.link_loss: its gains, if they verify and are
    mean-square stable at the loss, replace the lossy design's when better by the objective's figure (feasible: the
    larger loss margin, with bursty loss the smaller ρ of the Markov map; min_variance: the lower exact lossy
    MSE), or give the design if the lossy programs gave
    none; the kept design's ``how`` says what the two give."""
    if state.stopped():
        return
    problem = state.problem
    lossless = problem.with_options(problem.options.model_copy(update={"link_loss": None}))
    program = BlockProgram(lossless)
    report = program.solve()
    point = program.iterate() if report.usable else None
    check = _accepted(state, Program.LOSSLESS_DEFAULT, report, point)
    if check is None:
        return
    kept, default = state.kept, Kept(point, LOSSLESS_HOW, "block_diagonal", check)
    if kept is None:
        state.kept = default
        return
    by_mse = problem.options.objective == "min_variance"
    mine, theirs = _candidate_figures(state, kept.check), _candidate_figures(state, check)
    better = theirs[1] < mine[1] if by_mse else theirs[0] > mine[0]  # a tie keeps the lossy design
    trade = _trade(mine, theirs)
    if problem.bursty_loss:
        radii = kept.check.dynamics.mean_square_radius, check.dynamics.mean_square_radius
        trade += f"; ρ of the Markov second-moment map {radii[0]:.4g} and {radii[1]:.4g}"
        if not by_mse:  # the loss margin is of independent loss: the Markov ρ says which has more room
            better = radii[1] < radii[0]
    if better:
        how = f"{LOSSLESS_HOW}, kept over the design for the loss ({trade})"
        state.kept = Kept(point, how, "block_diagonal", check)
    else:
        state.kept = replace(kept, how=f"{kept.how} (against the default design without loss: {trade})")


LOSSLESS_HOW = "from the default design's block-diagonal SDP without loss"


def markov_program(state: DesignState, rung: Rung) -> None:
    """Bursty loss, no gains accepted yet: the mode-coupled program; its gains give the design if they verify and
    the exact Markov test proves them mean-square stable (the program's own feasibility decides nothing)."""
    if state.stopped():
        return
    program = MarkovProgram(state.problem)
    report = program.solve()
    point = program.iterate(report)
    check = _accepted(state, Program.MARKOV_PROGRAM, report, point)
    if check is not None:
        state.kept = Kept(point, MARKOV_HOW.format(modes=program.modes), "full", check)


MARKOV_HOW = "from the mode-coupled LMI of the Markov jump error system ({modes} loss modes)"


def _accepted(state: DesignState, program: Program, report: SolveReport, point: Iterate | None) -> GainsCheck | None:
    """Record a candidate's solve; its gains' check if they verify and are mean-square stable at options.link_loss
    by the exact test, else None."""
    problem = state.problem
    check = verify_gains(problem, point.gains) if point is not None else None
    state.run.record(Step.solved(program, report, point, check.dynamics if check else None))
    if check is None or not check.passed or mean_square_refusal(problem, check.dynamics) is not None:
        return None
    return check


def _candidate_figures(state: DesignState, check: GainsCheck) -> tuple[float, float]:
    """(loss margin, exact lossy MSE) of verified gains at options.link_loss; −∞ / ∞ where there is none."""
    from dse_engine.synthesis.min_variance import exact_mse

    margin = check.dynamics.loss_margin().value
    mse = exact_mse(state.run, check) if state.problem.noise is not None else np.inf
    return (-np.inf if margin is None else margin), mse


def _trade(lossy: tuple[float, float], default: tuple[float, float]) -> str:
    """What the design for the loss and the default design give: loss margins, and lossy MSEs with noise."""
    text = f"loss margin {lossy[0]:.4g} for the design for the loss, {default[0]:.4g} for the default design"
    if np.isfinite(lossy[1]) or np.isfinite(default[1]):
        text += f"; exact lossy MSE {lossy[1]:.6g} and {default[1]:.6g} at options.link_loss"
    return text


def _accept(state: DesignState, start: Start) -> None:
    state.start = start
    state.kept = Kept(start.point, start.how, "block_diagonal", start.check)


def outcome(state: DesignState) -> Start:
    """How the robust start ended: its verified point, or the failure the rungs it ran tell of."""
    if state.start is not None:
        return state.start
    problem, search, target = state.problem, state.search, state.target
    best = search.best_verified() if search is not None else None
    if best:
        return Start(None, "", Outcome.NOT_FOUND, not_certified_message(problem, target, best.certified, search))
    steps = search.steps if search is not None else []
    if problem.loses_messages and any(step.certified is not None for step in steps):
        return Start(
            None,
            "",
            Outcome.NOT_FOUND,
            "No gains the programs returned are mean-square stable at options.link_loss by the exact"
            f" second-moment test; {_loss_floor_clause(problem)}.",
        )
    infeasible = [step.attempt.rate for step in steps if step.report.infeasible]
    if infeasible:
        return Start(None, "", Outcome.LMI_INFEASIBLE, _infeasible_message(state, max(infeasible)))
    rows = ", ".join(state.plan.programs_of(state.stage, ROBUST_START))
    return Start(
        None,
        "",
        Outcome.SOLVER_FAILED,
        f"The solver failed on the block-diagonal program in all {len(state.run.history)} formulations tried"
        f" (history rows {rows}).",
    )


def failed(state: DesignState) -> DesignResult:
    """The result of a robust start that found no verified point."""
    start = outcome(state)
    return state.run.end(start.outcome, start.message)


def _loss_floor_clause(problem: Problem) -> str:
    floor = loss_floor(problem)
    return (
        f"the loss floor is {floor:.6g} (no gains are mean-square stable at a uniform loss at or above it)"
        if floor < 1
        else "the loss floor is 1 (no bound from the plant and graph)"
    )


def not_certified_message(
    problem: Problem, target: float, certified: float | None, search: RateSearch | None = None
) -> str:
    """Why no design is returned when none certifies ``target`` (``certified``: the best rate certified; ``search``:
    the rate search that tried, whose rate descent says how far the programs got), and what can change that: the
    plant and graph only when the rate floor, which no gains beat, is at or above the target."""
    best = "no rate is certified" if certified is None else f"the best rate certified is λ = {certified:.6g}"
    if problem.loses_messages:
        return (
            f"No design certifies mean-square decay at options.link_loss with λ ≤ {target:g}: {best} (mean-square);"
            f" {_loss_floor_clause(problem)}."
        )
    floor = rate_floor(problem)
    if floor >= target:
        return (
            f"No design certifies ρ(S) ≤ {target:g}: {best}, and the rate floor is {floor:.6g} (the largest |λ| of"
            " the modes no sensor sees): no gains beat it; add a sensor that sees those modes, or ask a larger"
            " options.rate."
        )
    descended = search is not None and any(step.attempt.goal == "margin" for step in search.steps)
    tried = " (the rate descent of objective 'fastest' included)" if descended else ""
    fastest = ", or objective 'fastest' for the least rate they certify"
    fastest = "" if problem.options.objective == "fastest" else fastest
    return (
        f"No design certifies ρ(S) ≤ {target:g}: {best} by the block-diagonal programs{tried}, and the rate floor"
        f" is {floor:.6g} (no sensor is missing for this rate): ask options.rate ≥ {certified or 1:.6g}{fastest}."
    )


def _infeasible_message(state: DesignState, rate: float | None) -> str:
    """Why the block-diagonal LMI (at ``rate``; None: plain stability) has no solution, and what is less
    conservative where the user can ask for it."""
    problem = state.problem
    at = "" if rate is None else f" at λ = {rate:.6g}"
    if problem.loses_messages:
        return (
            f"The lossy block-diagonal LMI is infeasible{at}: no Lyapunov function Σ e_iᵀQ_ie_i proves"
            f" mean-square decay at options.link_loss; {_loss_floor_clause(problem)}."
        )
    what = "exists" if rate is None else "certifies that rate"
    return f"The block-diagonal LMI is infeasible{at}: no Lyapunov function Σ e_iᵀQ_ie_i {what}{_full_q(state)}."


def _full_q(state: DesignState) -> str:
    """The clause naming Algorithm 1 (full Q) as less conservative, when these options can ask for it: objective
    feasible without options.rate (and without lost messages), within the size a full-Q design takes; else none."""
    options, stacked = state.problem.options, state.problem.stacked_states
    if options.lyapunov == "full" or stacked > state.limits.max_full_stacked_states:
        return ""
    if options.objective == "feasible" and options.rate is None:
        return "; options.lyapunov 'full' (Algorithm 1, a full Q) is less conservative"
    return "; Algorithm 1 (a full Q), less conservative, designs only objective 'feasible' without options.rate"
