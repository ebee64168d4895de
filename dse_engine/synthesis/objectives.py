"""The block-diagonal designs of every objective: the robust feasible start, fastest, min_variance.

All of them rest on the block program of :mod:`dse_engine.synthesis.block_program`, searched over
λ by :mod:`dse_engine.synthesis.rate`; every solve is a history row.

The robust start tries, in this order, until gains verify and their Q certifies
a rate λ ≤ the target (1, or options.rate):

1. the block-diagonal SDP as it always was (λ = 1, unscaled; its verified
   gains accepted as before), unless the search needs a rate program anyway;
2. the rate program scaled by ρ(A) at λ = target·(1 − 10⁻³), a rate slightly
   below the target: at exactly 1 the wanted Q sits on the boundary;
3. continuation from λ = 1.1·ρ(A) down to that λ, the coordinates rescaled by
   each step's Q (see :class:`dse_engine.synthesis.blocks.BlockVariables`);
4. the same λ with a 100× smaller margin, in the best coordinates found;
5. SCS instead of Clarabel, its answer verified like any other.

``fastest`` (lossless) needs no start: its rate descent (:meth:`RateSearch.shrink`) begins at λ = 1 on the margin
program, and the robust start (then the bisection) runs only if the descent certifies nothing.

Lost messages (options.link_loss): every program above is its lossy variant (the mean-square LMI of
:mod:`dse_engine.synthesis.block_program`), λ is a certified mean-square rate, and gains are accepted only
when they also pass the exact second-moment test at that loss (:meth:`RateSearch.accepts`). ``fastest``
compares candidates by ρ(T_p) and is not polished (the polish lowers ρ(S), not ρ(T_p)); ``min_variance``
compares them by the exact lossy MSE.
"""

from __future__ import annotations

import numpy as np

from dse_engine.checks.loss import (
    certified_mean_square_rate,
    loss_floor,
    lossy_mse,
    mean_square_radius,
    mean_square_refusal,
)
from dse_engine.checks.performance import noise_covariance, rate_floor, steady_state_covariance
from dse_engine.checks.verification import GainsCheck, certified_rate, error_dynamics, spectral_radius, verify_gains
from dse_engine.model.gains import Gains
from dse_engine.model.problem import Problem
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.ladder import Program, bisection_bracket
from dse_engine.synthesis.polish import full_certificate, polish
from dse_engine.synthesis.rate import Attempt, RateSearch, node_scalings
from dse_engine.synthesis.result import DesignResult, Outcome
from dse_engine.synthesis.run import DesignRun, Step
from dse_engine.synthesis.solver import Iterate, SolveReport
from dse_engine.synthesis.variance_descent import certify, descend

BELOW_TARGET = 1 - 1e-3
# Clarabel iterations of a min-variance SDP that the descent follows: the paper's G_b and C4′ need 20–25,
# G_a's runs to the default 200 (2.7 s) without an answer, and the descent from the start reaches its floor;
# 40 leaves G_b and C4′ room and stops G_a's early.
MIN_VARIANCE_ITERATIONS = 40
DESCENT_GAIN = 1e-6  # relative MSE decrease below which the SDP's design (and its certificate) is kept


class Start:
    """The outcome of the robust start: a verified point and its verification, or why there is none."""

    def __init__(
        self,
        point: Iterate | None,
        how: str,
        outcome: Outcome | None = None,
        message: str = "",
        check: GainsCheck | None = None,
    ):
        self.point, self.how, self.outcome, self.message, self.check = point, how, outcome, message, check


def new_search(run: DesignRun, quick: bool = False) -> RateSearch:
    return RateSearch(run.problem, run.record, run.stop_requested, quick)


def robust_start(run: DesignRun, search: RateSearch, target: float = 1.0, accept_plain: bool = True) -> Start:
    """The documented sequence of formulations (module docstring) until one gives a verified point."""
    problem = run.problem
    if target >= 1 and accept_plain:
        report, point, check = plain_design(run)
        if check is not None and check.passed and mean_square_refusal(problem, point.gains, check.S) is None:
            return Start(point, "from the block-diagonal SDP", check=check)
        if report.infeasible:
            return Start(None, "", Outcome.LMI_INFEASIBLE, _infeasible_message(problem, None))
    goal = target * BELOW_TARGET

    def accepted() -> Start | None:
        step = search.best_verified(at_most=target)
        if step is None:
            return None
        return Start(step.point, f"from the rate program (λ = {step.attempt.rate:.6g})", check=search.check(step))

    for label, action in (
        (Program.RATE_RETRY, lambda: search.try_rate(Attempt(rate=goal), Program.RATE_RETRY)),
        (Program.CONTINUATION, lambda: search.descend(goal, 1.1 * max(1.0, spectral_radius(problem.A)))),
        (
            Program.MARGIN_RETRY,
            lambda: search.try_rate(Attempt(rate=goal, margin_scale=0.01), Program.MARGIN_RETRY, True),
        ),
        (Program.SCS_RETRY, lambda: search.try_rate(Attempt(solver="SCS", rate=goal), Program.SCS_RETRY, True)),
    ):
        if run.stop_requested():
            return Start(None, "", Outcome.CANCELLED)
        action()
        if (start := accepted()) is not None:
            start.how += f" after {label.replace('_', ' ')}"
            return start
    best = search.best_verified()
    if best:
        return Start(None, "", Outcome.NOT_FOUND, _not_certified_message(problem, target, best.certified))
    if problem.loses_messages and any(step.certified is not None for step in search.steps):
        return Start(
            None,
            "",
            Outcome.NOT_FOUND,
            "No gains the programs returned are mean-square stable at options.link_loss by the exact"
            f" second-moment test; {_loss_floor_clause(problem)}.",
        )
    infeasible = [step.attempt.rate for step in search.steps if step.report.infeasible]
    if infeasible:
        return Start(None, "", Outcome.LMI_INFEASIBLE, _infeasible_message(problem, max(infeasible)))
    return Start(
        None,
        "",
        Outcome.SOLVER_FAILED,
        f"The solver failed on the block-diagonal program in all {len(run.history)} formulations tried"
        " (history rows block_diagonal, rate_retry, continuation, margin_retry, scs_retry).",
    )


def _loss_floor_clause(problem: Problem) -> str:
    floor = loss_floor(problem)
    return (
        f"the loss floor is {floor:.6g} (no gains are mean-square stable at a uniform loss at or above it)"
        if floor < 1
        else "the loss floor is 1 (no bound from the plant and graph)"
    )


def _not_certified_message(problem: Problem, target: float, certified: float | None) -> str:
    best = "no rate is certified" if certified is None else f"the best rate certified is λ = {certified:.6g}"
    if problem.loses_messages:
        return (
            f"No design certifies mean-square decay at options.link_loss with λ ≤ {target:g}: {best} (mean-square);"
            f" {_loss_floor_clause(problem)}."
        )
    return f"No design certifies ρ(S) ≤ {target:g}: {best}."


def _infeasible_message(problem: Problem, rate: float | None) -> str:
    """Why the block-diagonal LMI (at ``rate``; None: plain stability) has no solution."""
    at = "" if rate is None else f" at λ = {rate:.6g}"
    if problem.loses_messages:
        return (
            f"The lossy block-diagonal LMI is infeasible{at}: no Lyapunov function Σ e_iᵀQ_ie_i proves"
            f" mean-square decay at options.link_loss; {_loss_floor_clause(problem)}."
        )
    if rate is None:
        return (
            "The block-diagonal LMI is infeasible: no Lyapunov function Σ e_iᵀQ_ie_i exists;"
            " lyapunov = 'full' (Algorithm 1) is less conservative."
        )
    return (
        f"The block-diagonal LMI is infeasible{at}: no Lyapunov function"
        " Σ e_iᵀQ_ie_i certifies that rate; lyapunov = 'full' (Algorithm 1) is less conservative."
    )


def plain_design(run: DesignRun) -> tuple[SolveReport, Iterate | None, GainsCheck | None]:
    """The block-diagonal SDP as it always was (λ = 1, unscaled), recorded: its report, point and the point's check."""
    program = BlockProgram(run.problem)
    report = program.solve()
    point = program.iterate() if report.usable else None
    check = verify_gains(run.problem, point.gains) if point is not None else None
    run.record(Step.solved(Program.BLOCK_DIAGONAL, report, point, check.dynamics if check else None))
    return report, point, check


def _failed(run: DesignRun, start: Start) -> DesignResult:
    if start.outcome is Outcome.CANCELLED:
        return run.cancelled()
    return run.end(start.outcome, start.message)


def design_feasible(run: DesignRun) -> DesignResult:
    """Any verified block-diagonal design (certifying options.rate when given)."""
    run.start = "block_diagonal"
    target = run.problem.options.rate or 1.0
    start = robust_start(run, new_search(run), target)
    if start.point is None:
        return _failed(run, start)
    return run.conclude(start.point, start.how, check=start.check)


def design_fastest(run: DesignRun, with_polish: bool, with_default: bool) -> DesignResult:
    """The rate descent on the certified λ (with lost messages: the bisection), then (if ``with_polish``, the
    plan's choice by size) a polish of ρ(S) kept only if verified and better.

    ``with_default`` (the plan's choice by size): the plain block-diagonal SDP first, the default design's first
    rung; its verified gains are returned if nothing faster verifies, so that fastest is never slower than it.
    The robust start runs only where the descent certifies nothing (or with loss, to seed the bisection).
    """
    problem, options = run.problem, run.problem.options
    run.start = "block_diagonal"
    default = None
    if with_default and options.rate is None:
        _, plain, plain_check = plain_design(run)
        if plain_check is not None and plain_check.passed and mean_square_refusal(problem, plain.gains) is None:
            default = (plain, plain_check)
    search = new_search(run, quick=True)  # a dozen solves, every answer verified: Clarabel's quick settings
    floor, (tolerance, steps) = rate_floor(problem), bisection_bracket(problem.stacked_states)
    if not problem.loses_messages:
        search.shrink(floor, tolerance, steps)
    by_radius = not problem.loses_messages  # what fastest lowers: ρ(S) (with loss, the certified mean-square rate)
    found, start = "from the rate descent on λ", None
    if search.best_verified(at_most=1.0, fastest=by_radius) is None:  # verifies the step likely kept below
        start = robust_start(run, search, accept_plain=False)  # straight to the rate program: it seeds the search
        if start.point is None:
            if default is not None and start.outcome is not Outcome.CANCELLED:
                return run.conclude(default[0], _DEFAULT_HOW, check=default[1])
            return _failed(run, start)
        search.bisect(floor, tolerance, steps)
        found = "from the bisection on λ"
    if run.stop_requested():
        return run.cancelled()
    best = search.best_verified(at_most=options.rate or np.inf, fastest=by_radius) or search.best_verified()
    point, how, check = (best.point, found, search.check(best)) if best else (start.point, start.how, start.check)
    rate = best.certified if best else search.certified(check.dynamics, point)
    if options.rate is not None and (rate is None or rate > options.rate):
        return run.end(Outcome.NOT_FOUND, _not_certified_message(problem, options.rate, rate))
    lyapunov = "block_diagonal"
    if with_polish:
        polished = _polish(run, check, rate)
        if polished is not None:
            (point, check), lyapunov, how = polished, "full", how + ", then polished (BFGS on ρ(S))"
    if default is not None and _speed(problem, default) < _speed(problem, (point, check)):
        (point, check), lyapunov, how = default, "block_diagonal", _DEFAULT_HOW
    return run.conclude(point, how, lyapunov, check)


POLISH_NOTE = (
    "a BFGS step on ρ(S) without an SDP, so not certified yet; the polished gains are kept only if they verify"
    " and a full Q certifies their rate"
)

DESCENT_NOTE = (
    "BFGS on the exact MSE without an SDP, its objective the exact MSE of the descended gains; they are kept only"
    " if they verify, lower the exact MSE and a full Q certifies them"
)

_DEFAULT_HOW = "from the block-diagonal SDP, the default design's: no faster gains verified"


def _speed(problem: Problem, candidate: tuple[Iterate, GainsCheck]) -> float:
    """What fastest compares: ρ(S), or with lost messages the exact ρ(T_p) (E‖e(t)‖² decays like ρ(T_p)^t)."""
    point, check = candidate
    if not problem.loses_messages:
        return check.dynamics.spectral_radius
    radius = mean_square_radius(problem, point.gains, check.S)
    return np.inf if radius is None else radius


def _polish(run: DesignRun, check: GainsCheck, rate: float) -> tuple[Iterate, GainsCheck] | None:
    """The polished point with a full-Q certificate and its verification, if it verifies and beats both
    ρ(S) and λ of the gains ``check`` verified; else None."""
    problem = run.problem

    def on_round(k: int, candidate: Gains, value: float) -> None:
        # gains found without an SDP and not yet certified: no Q, the row's objective is the round's ρ(S)
        report = SolveReport("uncertified", value, 0.0)
        run.record(Step(Program.POLISH, report, value, gains=candidate, note=POLISH_NOTE))

    candidate = polish(problem, check.dynamics.gains, on_round=on_round, stop=run.stop_requested)
    dynamics = error_dynamics(problem, candidate)
    if not dynamics.spectral_radius < check.verification.spectral_radius * (1 - 1e-6):
        return None
    polished = verify_gains(problem, dynamics)
    if not polished.passed:
        return None
    Q = full_certificate(dynamics.S, dynamics.spectral_radius)
    polished_rate = certified_rate(dynamics.S, Q) if Q is not None else None
    if polished_rate is None or polished_rate > rate:
        return None
    return Iterate(Q=Q, P=np.linalg.inv(Q), gains=candidate), polished


def design_min_variance(run: DesignRun, with_descent: bool) -> DesignResult:
    """The min-variance SDP (retried rescaled, then with SCS); of its design and the robust start's, the lower
    exact MSE is kept: with Q spanning many decades (the paper's G_a: 1 to 10⁹) the gains recovered from
    the SDP can be less accurate than the bound it proves, and the choice rests on exact figures only.

    ``with_descent`` (the plan's choice by size): instead of the SCS retry, a descent on the exact MSE from the
    kept design, whose gains replace it if they verify and lower the exact MSE.
    """
    problem, options = run.problem, run.problem.options
    run.start = "block_diagonal"
    search = new_search(run)
    # The plain SDP is one candidate (so the result is never worse than the default design's).
    start = robust_start(run, search, options.rate or 1.0)
    if start.point is None:
        return _failed(run, start)
    candidates = [(start.point, start.how, start.check)]
    retries = [
        (Program.MIN_VARIANCE, None, "CLARABEL"),
        (Program.MIN_VARIANCE_RESCALED, node_scalings(start.point.Q, problem), "CLARABEL"),
    ]
    if not with_descent:
        retries.append((Program.MIN_VARIANCE_SCS, None, "SCS"))
    for label, scalings, solver in retries:
        if run.stop_requested():
            return run.cancelled()
        program = BlockProgram(problem, "min_variance", scalings=scalings, plant_scaled=True, rate=options.rate)
        report = program.solve(solver=solver, max_iterations=MIN_VARIANCE_ITERATIONS if with_descent else None)
        point = program.iterate() if report.usable else None
        check = verify_gains(problem, point.gains) if point is not None else None
        run.record(Step.solved(label, report, point, check.dynamics if check else None))
        if check is not None and check.passed and _meets_rate(problem, point, check):
            candidates.append((point, "from the min-variance SDP", check))
            break
    mse, (point, how, check) = min(((_exact_mse(run, c[2]), c) for c in candidates), key=lambda scored: scored[0])
    lyapunov = "block_diagonal"
    if with_descent:
        descended = _descend(run, check, mse)
        if descended is not None:
            (point, check), lyapunov, how = descended, "full", how + ", then descended (BFGS on the exact MSE)"
    return run.conclude(point, how, lyapunov, check)


def _descend(run: DesignRun, check: GainsCheck, before: float) -> tuple[Iterate, GainsCheck] | None:
    """The gains of a descent on the exact MSE from those ``check`` verified (whose exact MSE is ``before``), with
    a full Q certifying them (and options.rate), and their verification; None unless they verify and lower the
    exact MSE."""
    problem, rate = run.problem, run.problem.options.rate
    candidate, _ = descend(problem, check.dynamics.gains, limit=rate, stop=run.stop_requested)
    dynamics = error_dynamics(problem, candidate)
    descended = verify_gains(problem, dynamics)
    Q = certify(problem, dynamics, rate, descended.stein) if dynamics.spectral_radius < (rate or 1.0) else None
    point = Iterate(Q=Q, P=np.linalg.inv(Q), gains=candidate) if Q is not None else None
    after = _exact_mse(run, descended)
    # the row's objective is the exact MSE of the descended gains, the figure the descent minimises
    status = "certified" if point is not None else "uncertified"
    objective = after if np.isfinite(after) else None
    report = SolveReport(status, objective, 0.0)
    note = DESCENT_NOTE if point is not None else f"{DESCENT_NOTE}; no full Q certifies these gains: not kept"
    run.record(Step(Program.MIN_VARIANCE_DESCENT, report, objective, point, dynamics, candidate, note=note))
    if point is None or not descended.passed or not after < before * (1 - DESCENT_GAIN):
        return None
    return point, descended


def _exact_mse(run: DesignRun, check: GainsCheck) -> float:
    """tr Σ_e of the gains ``check`` verified, from its S and ρ(S); with lost messages the exact lossy MSE."""
    dynamics = check.dynamics
    if run.problem.loses_messages:
        mse, _ = lossy_mse(run.problem, dynamics.gains, run.problem.link_loss, dynamics.S)
        return float(np.sum(mse)) if mse is not None else np.inf
    V = noise_covariance(run.problem, dynamics.gains)
    covariance = steady_state_covariance(dynamics.S, V, dynamics.spectral_radius)
    return float(np.trace(covariance)) if covariance is not None else np.inf


def _meets_rate(problem, point: Iterate, check: GainsCheck) -> bool:
    """Whether the point's own Q certifies options.rate (always true without one) and, with lost messages, its
    gains are mean-square stable at options.link_loss by the exact test; ``check`` is of its gains."""
    if problem.loses_messages:
        if mean_square_refusal(problem, point.gains, check.S) is not None:
            return False
        rate = certified_mean_square_rate(problem, point.gains, point.Q, check.S)
        return problem.options.rate is None or (rate is not None and rate <= problem.options.rate)
    if problem.options.rate is None:
        return True
    rate = certified_rate(check.S, point.Q)
    return rate is not None and rate <= problem.options.rate
