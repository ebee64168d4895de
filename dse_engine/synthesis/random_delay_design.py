"""A design for random delays (options.link_delay with {"model": "random"}): candidates judged by the exact
mean-square analysis of :mod:`dse_engine.checks.random_delays` alone.

The candidates are the design without delays and the gains the delay search of
:mod:`dse_engine.synthesis.delay_design` finds for fixed delays: every edge at its longest delay, and at its
most probable one (where they differ and some edge is late). A candidate is accepted only if the certificate of
the random delays (X = T(X) + I ≻ 0 with X − T(X) ≻ 0) proves it mean-square stable; of those, the lowest exact
steady-state MSE (with noise) or the smallest ρ(T) (without) is kept. This is a choice among candidates, not a
search on T itself: a result without an accepted candidate proves nothing about other gains, and says so.

The result's verification and performance are then those of the random delays: spectral_radius is ρ(T)^{1/2},
the rate at which the root-mean-square error decays, mean_square_spectral_radius is ρ(T), settling_steps and
peak_gain are those of the mean error (E z(t+1) = Z̄ E z(t)), and information_floor_mse is the floor with each
edge at its shortest delay, which bounds from below every observer that receives the messages no earlier.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dse_engine.checks.information_floor import InformationFloorError, information_floor_mse
from dse_engine.checks.performance import centralized_kalman_mse, rate_floor, transient
from dse_engine.checks.quality import Certificate, Performance
from dse_engine.checks.random_delays import RandomDelayFigures, late_changes, random_delay_figures
from dse_engine.checks.verification import Verification, check_structure
from dse_engine.model.gains import Gains
from dse_engine.model.link_delays import DelayLaw
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.delay_design import design_for_delays
from dse_engine.synthesis.late_messages import not_found, search_rows, without_start
from dse_engine.synthesis.result import DesignResult, IterationRecord, Outcome
from dse_engine.synthesis.run import IterationCallback, StopRequest

UNDELAYED = "the design without delays"


@dataclass(frozen=True)
class Candidate:
    """Gains tried for the random delays and their exact figures."""

    name: str
    gains: Gains
    figures: RandomDelayFigures

    @property
    def score(self) -> float:
        """What the kept candidate minimises: the exact MSE with noise, else ρ(T); ∞ if not proven stable."""
        figures = self.figures
        if not figures.stable or figures.mean_square_radius is None:
            return np.inf
        if figures.steady_state_mse is not None:
            return figures.steady_state_mse
        return figures.mean_square_radius


def fixed_cases(laws: tuple[DelayLaw, ...]) -> list[tuple[str, tuple[int, ...]]]:
    """The fixed delays whose designs are candidates: the longest and the most probable delay of every edge."""
    longest = tuple(len(law) - 1 for law in laws)
    likeliest = tuple(int(np.argmax(law)) for law in laws)
    cases = [("every edge at its longest delay", longest)]
    if likeliest != longest and any(likeliest):
        cases.append(("every edge at its most probable delay", likeliest))
    return cases


def for_random_delays(
    problem: Problem,
    base: DesignResult,
    *,
    on_iteration: IterationCallback | None = None,
    should_stop: StopRequest | None = None,
) -> DesignResult:
    """The result for ``problem`` (whose options.link_delay is random) from ``base``, its design without delays."""
    laws = problem.random_delays
    assert laws is not None
    if not base.feasible:
        return without_start(base, "design for the random delays")
    started = time.perf_counter()
    history = list(base.history)
    start = base.numeric_gains(problem)
    candidates = [Candidate(UNDELAYED, start, random_delay_figures(problem, start, laws))]
    _record(history, candidates[-1], started, on_iteration)
    for name, delays in fixed_cases(laws):
        if should_stop is not None and should_stop():
            break
        found = design_for_delays(problem, start, delays, objective=problem.options.objective, stop=should_stop)
        search_rows(found, history, started, on_iteration)
        if found.verified:
            candidates.append(
                Candidate(f"the design for {name}", found.gains, random_delay_figures(problem, found.gains, laws))
            )
            _record(history, candidates[-1], started, on_iteration)
    if should_stop is not None and should_stop():
        return base.model_copy(update={"outcome": Outcome.CANCELLED, "history": history, "gains": None})
    best = min(candidates, key=lambda candidate: candidate.score)
    common = {"history": history, "seconds": base.seconds + time.perf_counter() - started}
    tried = "; ".join(f"{c.name}: {_verdict(c.figures)}" for c in candidates)
    verification = _verification(problem, best)
    if not verification.passed:
        message = (
            f"No gains found for these random delays: no candidate is proven mean-square stable ({tried}). This does"
            " not prove that no gains exist; shorter delays, or edges that shorten the hops, make it easier."
        )
        return not_found(base, message, verification, common)
    message = (
        f"Designed for random delays: of the candidates ({tried}), {best.name} is kept, proven mean-square stable"
        f" on the delayed error system ({best.figures.augmented_states} states) by the certificate of its"
        " second-moment map. Verification and performance are those of the random delays; this is a choice among"
        " candidates, not a search on the random delays."
    )
    return base.model_copy(
        update={
            "outcome": Outcome.FEASIBLE,
            "message": message,
            "verification": verification,
            "certificate": Certificate(lyapunov="full"),
            "performance": _performance(problem, best, laws),
            "gains": best.gains.to_document(problem),
            **common,
        }
    )


def _verdict(figures: RandomDelayFigures) -> str:
    if not figures.stable:
        return figures.note or "not proven mean-square stable"
    if figures.steady_state_mse is not None:
        return f"ρ(T) = {figures.mean_square_radius:.6g}, exact MSE {figures.steady_state_mse:.6g}"
    return f"ρ(T) = {figures.mean_square_radius:.6g}"


def _record(history: list[IterationRecord], candidate: Candidate, started: float, on_iteration) -> None:
    """A history row for one candidate's exact figures under the random delays."""
    figures = candidate.figures
    row = IterationRecord(
        index=len(history),
        program="random_delay_check",
        objective=figures.steady_state_mse,
        complementarity_gap=None,
        spectral_radius=figures.mean_square_radius,
        nmi_max_eigenvalue=None,
        solver_status="proven stable" if figures.stable else "not proven stable",
        seconds=time.perf_counter() - started,
        note=f"{candidate.name} under the random delays: {_verdict(figures)}",
    )
    history.append(row)
    if on_iteration is not None:
        on_iteration(row)


def _verification(problem: Problem, candidate: Candidate) -> Verification:
    """The structure of W and the certificate of the random delays (the Lyapunov fields stay null)."""
    figures = candidate.figures
    structure_ok, row_error, reasons = check_structure(problem, candidate.gains.W)
    reasons = list(reasons)
    radius = figures.mean_square_radius
    if not figures.stable:
        reasons.append(figures.note or "not proven mean-square stable under the random delays")
    elif radius is None:
        reasons.append("proven mean-square stable, but the spectral radius of its second-moment map did not converge")
    return Verification(
        passed=not reasons,
        spectral_radius=float("inf") if radius is None else float(np.sqrt(radius)),
        lyapunov_min_eigenvalue=None,
        lyapunov_decrease=None,
        lyapunov_rounding_bound=None,
        max_row_sum_error=row_error,
        structure_ok=structure_ok,
        reasons=tuple(reasons),
    )


def mean_transition(problem: Problem, gains: Gains, laws: tuple[DelayLaw, ...]) -> Matrix:
    """Z̄ = E Z(δ), which moves the mean error: E z(t+1) = Z̄ E z(t)."""
    punctual, changes = late_changes(problem, gains, laws)
    mean = punctual.transition.copy()
    for law, late in zip(laws, changes, strict=True):
        mean += sum(p * change for p, change in zip(law, late, strict=True))
    return mean


def _performance(problem: Problem, candidate: Candidate, laws: tuple[DelayLaw, ...]) -> Performance:
    figures = candidate.figures
    settling, peak = transient(mean_transition(problem, candidate.gains, laws))
    ids = problem.node_ids
    mse = None if figures.node_mse is None else dict(zip(ids, figures.node_mse, strict=True))
    shortest = tuple(next(d for d, p in enumerate(law) if p > 0) for law in laws)
    floor = None
    if problem.noise is not None:
        try:
            floor = information_floor_mse(problem, link_delay=shortest)
        except InformationFloorError:
            floor = None
    names = [f"{ids[j]}->{ids[i]}" for j, i in problem.edges]
    return Performance(
        spectral_radius=float(np.sqrt(figures.mean_square_radius)),
        settling_steps=settling,
        peak_gain=peak,
        rate_floor=rate_floor(problem),
        steady_state_mse=mse,
        centralized_kalman_mse=centralized_kalman_mse(problem),
        information_floor_mse=floor,
        mean_square_spectral_radius=figures.mean_square_radius,
        link_delay=dict(zip(names, (len(law) - 1 for law in laws), strict=True)),
        link_delay_probabilities=dict(zip(names, (list(law) for law in laws), strict=True)),
        delayed_states=figures.augmented_states,
    )
