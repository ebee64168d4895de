"""The rung actions of ``fastest``: the default design's SDP, the rate descent, the bisection, the polish.

Lossless, the rate descent (:meth:`RateSearch.rate_descent`) needs no start: it begins at λ = 1 on the margin
program, and the robust start (then the bisection) runs only if the descent certifies nothing. With lost
messages fastest compares candidates by ρ(T_p) and is not polished (the polish lowers ρ(S), not ρ(T_p)); its
robust start seeds the bisection. Where the plan puts the plain block-diagonal SDP first (the default design's
first rung), its verified gains are returned if nothing faster verifies, so fastest is never slower than it
(:meth:`~dse_engine.synthesis.state.DesignState.conclusion`).
"""

from __future__ import annotations

import numpy as np

from dse_engine.checks.loss import mean_square_refusal
from dse_engine.checks.performance import rate_floor
from dse_engine.checks.verification import GainsCheck, certified_rate, error_dynamics, verify_gains
from dse_engine.model.gains import Gains
from dse_engine.synthesis.ladder import Program, Rung
from dse_engine.synthesis.polish import full_certificate, polish
from dse_engine.synthesis.result import Outcome
from dse_engine.synthesis.robust_start import not_certified_message, plain_design
from dse_engine.synthesis.run import DesignRun, Step
from dse_engine.synthesis.solver import Iterate, SolveReport
from dse_engine.synthesis.state import DesignState, Kept

POLISH_NOTE = (
    "a BFGS step on ρ(S) without an SDP, so not certified yet; the polished gains are kept only if they verify"
    " and a full Q certifies their rate"
)

DEFAULT_HOW = "from the block-diagonal SDP, the default design's: no faster gains verified"


def default_design(state: DesignState, rung: Rung) -> None:
    """The plain block-diagonal SDP, the default design's first rung: its verified gains are a candidate."""
    problem = state.problem
    _, plain, check = plain_design(state.run)
    if check is not None and check.passed and mean_square_refusal(problem, check.dynamics) is None:
        state.default = Kept(plain, DEFAULT_HOW, "block_diagonal", check)


def rate_descent(state: DesignState, rung: Rung) -> None:
    """The margin program from λ = 1 down to the rate floor; if it certifies a rate ≤ 1, its best step is kept."""
    search = state.rate_search()
    search.rate_descent(rate_floor(state.problem), rung.settings["tolerance"], rung.settings["steps"])
    # verifies the step likely kept below
    if search.best_verified(at_most=1.0, fastest=not state.problem.loses_messages) is not None:
        _keep_best(state, "from the rate descent on λ")


def bisection(state: DesignState, rung: Rung) -> None:
    """Bisection on the certified λ from the robust start's point down to the rate floor."""
    search = state.rate_search()
    search.bisect(rate_floor(state.problem), rung.settings["tolerance"], rung.settings["steps"])
    _keep_best(state, "from the bisection on λ")


def _keep_best(state: DesignState, found: str) -> None:
    """Keep the search's best verified step (the least ρ(S); with loss, the least certified rate) that meets
    options.rate, or the robust start's point; without a certificate of options.rate the run ends not found."""
    if state.stopped():
        return
    problem, search, required = state.problem, state.search, state.problem.options.rate
    by_radius = not problem.loses_messages  # what fastest lowers: ρ(S) (with loss, the certified mean-square rate)
    best = search.best_verified(at_most=required or np.inf, fastest=by_radius) or search.best_verified()
    if best:
        point, how, check = best.point, found, search.check(best)
    else:
        point, how, check = state.kept.point, state.kept.how, state.kept.check
    rate = best.certified if best else search.certified(check.dynamics, point)
    if required is not None and (rate is None or rate > required):
        state.answer = state.run.end(Outcome.NOT_FOUND, not_certified_message(problem, required, rate, search))
        return
    state.kept, state.rate = Kept(point, how, "block_diagonal", check), rate


def polish_kept(state: DesignState, rung: Rung) -> None:
    """BFGS on ρ(S) from the kept gains; the polished gains replace them only if verified and better."""
    polished = _polish(state.run, state.kept.check, state.rate)
    if polished is not None:
        point, check = polished
        state.kept = Kept(point, state.kept.how + ", then polished (BFGS on ρ(S))", "full", check)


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
