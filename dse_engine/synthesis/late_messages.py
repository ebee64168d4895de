"""A design for late messages (options.link_delay): the design without delays, then a search on the delayed
error system from its gains (:mod:`dse_engine.synthesis.delay_design`), judged by the delayed system alone.

The verification, certificate and performance of the result are then the delayed error system's: ρ(Z), a decay
rate proven from the gains (:meth:`~dse_engine.checks.delays.DelayedErrorSystem.certified_rate`), the exact MSE,
and the information floor with the delays added to the hop distances. A search that ends with ρ(Z) ≥ 1 proves
nothing about other gains, and the result says so.
"""

from __future__ import annotations

import time

from dse_engine.checks.delays import DelayFigures, delayed_error_system
from dse_engine.checks.information_floor import InformationFloorError, information_floor_mse
from dse_engine.checks.performance import centralized_kalman_mse, rate_floor, transient
from dse_engine.checks.quality import Certificate, Performance
from dse_engine.checks.verification import Verification, check_structure
from dse_engine.model.problem import Problem
from dse_engine.synthesis.delay_design import RADIUS_SEARCH, DelayDesign, design_for_delays
from dse_engine.synthesis.result import DesignResult, IterationRecord, Outcome
from dse_engine.synthesis.run import IterationCallback, StopRequest


def for_late_messages(
    problem: Problem,
    base: DesignResult,
    *,
    on_iteration: IterationCallback | None = None,
    should_stop: StopRequest | None = None,
) -> DesignResult:
    """The result for ``problem`` (whose options.link_delay is set) from ``base``, its design without delays."""
    delays = problem.link_delays
    assert delays is not None
    if not base.feasible:
        return without_start(base, "search for the delays")
    started = time.perf_counter()
    found = design_for_delays(
        problem, base.numeric_gains(problem), delays, objective=problem.options.objective, stop=should_stop
    )
    history = list(base.history)
    search_rows(found, history, started, on_iteration)
    if should_stop is not None and should_stop():
        return base.model_copy(update={"outcome": Outcome.CANCELLED, "history": history, "gains": None})
    figures = found.figures
    verification = _verification(problem, found)
    common = {"history": history, "seconds": base.seconds + time.perf_counter() - started}
    if not verification.passed:
        message = (
            "No gains found for these late messages: the search on the delayed error system"
            f" ({figures.augmented_states} states) from the design without delays ended at {_radius(figures)}."
            " This does not prove that no gains exist; shorter delays, or edges that shorten the hops, make it"
            " easier."
        )
        return not_found(base, message, verification, common)
    message = (
        f"Designed for late messages: the gains of the design without delays were searched on the delayed error"
        f" system ({figures.augmented_states} states), which is stable with a certified decay rate"
        f" λ = {figures.certified_rate:.6g} (ρ = {figures.spectral_radius:.6g}). Verification and performance are"
        " those of the delayed error system."
    )
    return base.model_copy(
        update={
            "outcome": Outcome.FEASIBLE,
            "message": message,
            "verification": verification,
            "certificate": Certificate(lyapunov="full", rate_bound=figures.certified_rate),
            "performance": _performance(problem, found),
            "gains": found.gains.to_document(problem),
            **common,
        }
    )


def without_start(base: DesignResult, what: str) -> DesignResult:
    """``base`` (no verified gains without delays), its message saying that the ``what`` did not run."""
    note = f" No {what} ran: there are no verified gains without delays to start it from."
    return base.model_copy(update={"message": base.message + note})


def not_found(base: DesignResult, message: str, verification: Verification, common: dict) -> DesignResult:
    """The not_found result of a design for delays: ``base`` with no gains and the ``verification`` that failed."""
    update = {"outcome": Outcome.NOT_FOUND, "message": message, "verification": verification}
    return base.model_copy(update={**update, "certificate": None, "performance": None, "gains": None, **common})


def search_rows(
    found: DelayDesign, history: list[IterationRecord], started: float, on_iteration: IterationCallback | None
) -> None:
    """Append a history row for each search of the delay design (``started``: the clock of its seconds)."""
    for name, report in found.searches:
        row = IterationRecord(
            index=len(history),
            program="delay_radius" if name == RADIUS_SEARCH else "delay_mse",
            objective=report.value,
            complementarity_gap=None,
            spectral_radius=found.figures.spectral_radius if report is found.searches[-1][1] else None,
            nmi_max_eigenvalue=None,
            solver_status=report.reason,
            seconds=time.perf_counter() - started,
            note=f"{name}: {report.describe()}",
        )
        history.append(row)
        if on_iteration is not None:
            on_iteration(row)


def _radius(figures: DelayFigures) -> str:
    if figures.spectral_radius is None:
        return f"a size whose figures are not computed ({figures.note})"
    return f"ρ = {figures.spectral_radius:.6g}"


def _verification(problem: Problem, found: DelayDesign) -> Verification:
    """The independent check of the gains on the delayed error system: structure of W, ρ(Z) < 1 and a decay
    rate below 1 proven from Z and its certificate (the Lyapunov fields stay null: the proof is the rate)."""
    figures = found.figures
    structure_ok, row_error, reasons = check_structure(problem, found.gains.W)
    reasons = list(reasons)
    radius = figures.spectral_radius
    if radius is None or not radius < 1:
        reasons.append(figures.note or "the delayed error system is not stable")
    elif figures.certified_rate is None:
        reasons.append(
            f"ρ = {radius:.6g} < 1 for the delayed error system, but no certificate proves a decay rate below 1 in"
            " floating point"
        )
    return Verification(
        passed=not reasons,
        spectral_radius=float("inf") if radius is None else radius,
        lyapunov_min_eigenvalue=None,
        lyapunov_decrease=None,
        lyapunov_rounding_bound=None,
        max_row_sum_error=row_error,
        structure_ok=structure_ok,
        reasons=tuple(reasons),
    )


def _performance(problem: Problem, found: DelayDesign) -> Performance:
    figures = found.figures
    settling, peak = transient(delayed_error_system(problem, found.gains, figures.delays).transition)
    mse = None if figures.node_mse is None else dict(zip(problem.node_ids, figures.node_mse, strict=True))
    floor = None
    if problem.noise is not None:
        try:
            floor = information_floor_mse(problem, link_delay=figures.delays)
        except InformationFloorError:
            floor = None
    names = [f"{problem.node_ids[j]}->{problem.node_ids[i]}" for j, i in problem.edges]
    return Performance(
        spectral_radius=figures.spectral_radius,
        settling_steps=settling,
        peak_gain=peak,
        rate_floor=rate_floor(problem),
        steady_state_mse=mse,
        centralized_kalman_mse=centralized_kalman_mse(problem),
        information_floor_mse=floor,
        link_delay=dict(zip(names, figures.delays, strict=True)),
        delayed_states=figures.augmented_states,
    )
