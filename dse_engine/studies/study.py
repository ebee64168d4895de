"""A study: one design per single change of a problem, ranked — which edge or sensor to add, which may go.

The trilemma of the paper says feasibility can be bought with connectivity (an edge)
or with observability (a sensor row). :func:`study` tries each change of a list
(:mod:`dse_engine.studies.changes`) as its own design problem:

1. the candidate first goes through :func:`dse_engine.analyze`; one that cannot work
   (a source component not jointly detectable) is answered at once, with no SDP;
2. the others are designed with the study's objective and verified as usual;
3. results are ranked (:func:`rank`) and summed up in words (:func:`summarise`); each
   finished candidate makes a line for a terminal (:func:`dse_engine.studies.wording.progress_line`).

The pieces are separate so that a service can run each candidate as an ordinary
queued design and rebuild the document as results arrive::

    changes = candidate_changes(problem, ["add_edge"])
    for change in changes:
        candidate = apply_change(problem, change)
        answer = screen(candidate, change)  # a CandidateResult, or None: design it
        ...
    CandidateResult.from_document(change, result_json, design_id=...)
    study_document(objective, base, results, total=len(changes), status="running")

:func:`study` does it all in this process, or over a process pool.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_serializer

from dse_engine.checks.analysis import analyze
from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.document import parse_problem, problem_to_document
from dse_engine.model.options import Objective
from dse_engine.model.problem import Limits, Problem
from dse_engine.studies.changes import CHANGE, Change, ChangeRequest, apply_change, candidate_changes
from dse_engine.studies.wording import describe
from dse_engine.synthesis.algorithm import design
from dse_engine.synthesis.result import Outcome

OBJECTIVES: tuple[str, ...] = get_args(Objective)
Status = Literal["queued", "running", "succeeded", "cancelled", "failed"]  # as a design's
NOTABLE = 1e-3  # a figure this much (relatively) below the base's is an improvement; less is solver accuracy
# Verified gains first; then the runs that got furthest. not_detectable last: nothing can be designed.
OUTCOME_ORDER = {
    Outcome.FEASIBLE: 0,
    Outcome.NOT_FOUND: 1,
    Outcome.LMI_INFEASIBLE: 2,
    Outcome.SOLVER_FAILED: 3,
    Outcome.CANCELLED: 4,
    Outcome.NOT_DETECTABLE: 5,
}


def figures(document: dict[str, Any]) -> tuple[float | None, float | None]:
    """(ρ(S), total steady-state MSE) of a RESULT.json; None where the document has no such figure.

    ρ(S) is the verified one (for not_found too: how far the last gains got). The MSE
    is Σ_i E‖x − x̂_i‖² from ``performance.steady_state_mse``, present with noise only.
    """
    verification = document.get("verification") or {}
    performance = document.get("performance") or {}
    rho = verification.get("spectral_radius", performance.get("spectral_radius"))
    per_node = performance.get("steady_state_mse")
    mse = float(sum(per_node.values())) if per_node else None
    return rho, mse


class Figures(BaseModel):
    """The base problem's answer in a study."""

    outcome: Outcome
    spectral_radius: float | None = None
    mse: float | None = None


class CandidateResult(BaseModel):
    """One candidate's answer. ``design_id`` (service) and ``result`` (local RESULT.json) appear when set."""

    model_config = ConfigDict(frozen=True)

    change: Change
    outcome: Outcome
    spectral_radius: float | None = None
    mse: float | None = None
    message: str
    design_id: int | None = None
    result: dict[str, Any] | None = None

    @model_serializer(mode="wrap")
    def _drop_unset_links(self, handler: Callable[[Any], dict[str, Any]]) -> dict[str, Any]:
        data = handler(self)
        for key in ("design_id", "result"):
            if data.get(key) is None:
                data.pop(key, None)
        return data

    @classmethod
    def from_document(
        cls, change: Change, document: dict[str, Any], *, design_id: int | None = None, keep: bool = False
    ) -> CandidateResult:
        """The answer read from the candidate's RESULT.json; ``keep`` stores that document in ``result``."""
        rho, mse = figures(document)
        return cls(
            change=change,
            outcome=Outcome(document["outcome"]),
            spectral_radius=rho,
            mse=mse,
            message=document.get("message", ""),
            design_id=design_id,
            result=document if keep else None,
        )


class Progress(BaseModel):
    done: int = Field(ge=0)
    total: int = Field(ge=0)


class StudyDocument(BaseModel):
    status: Status
    objective: Objective
    progress: Progress
    base: Figures | None = None
    results: list[CandidateResult] = Field(description="Ranked: best first.")
    best: CandidateResult | None = Field(None, description="The top result when its gains are verified, else null.")
    summary: str


def figure_of(result: CandidateResult | Figures, objective: Objective) -> float | None:
    """The number the objective ranks by: the MSE for min_variance, else ρ(S)."""
    return result.mse if objective == "min_variance" else result.spectral_radius


def rank(results: Iterable[CandidateResult], objective: Objective) -> list[CandidateResult]:
    """Outcome first (verified gains above everything), then the objective's figure; ties keep input order."""

    def key(result: CandidateResult) -> tuple[int, float]:
        figure = figure_of(result, objective)
        return OUTCOME_ORDER[result.outcome], math.inf if figure is None else figure

    return sorted(results, key=key)  # sorted is stable


def screen(candidate: Problem, change: Change) -> CandidateResult | None:
    """The answer without any SDP when the analysis shows no observer can exist, else None."""
    analysis = analyze(candidate)
    if analysis.necessary_conditions_hold:
        return None
    return CandidateResult(change=change, outcome=Outcome.NOT_DETECTABLE, message=analysis.findings[0])


def result_document(result: Any, problem: Problem) -> dict[str, Any]:
    """A DesignResult as its RESULT.json, whether it is a pydantic model yet or not."""
    if hasattr(result, "model_dump"):
        return result.model_dump(mode="json")
    return result.to_document(problem)


def run_candidate(
    problem: Problem,
    change: Change,
    *,
    should_stop: Callable[[], bool] | None = None,
    limits: Limits | None = None,
    keep: bool = True,
) -> CandidateResult:
    """Screen and design one candidate in this process; with ``keep`` the answer holds its RESULT.json."""
    candidate = apply_change(problem, change, limits)
    screened = screen(candidate, change)
    if screened is not None:
        return screened
    result = design(candidate, should_stop=should_stop, limits=limits)
    return CandidateResult.from_document(change, result_document(result, candidate), keep=keep)


def design_base(
    problem: Problem, *, should_stop: Callable[[], bool] | None = None, limits: Limits | None = None
) -> Figures:
    """The base problem's figures, from a design like any candidate's."""
    result = design(problem, should_stop=should_stop, limits=limits)
    rho, mse = figures(result_document(result, problem))
    return Figures(outcome=result.outcome, spectral_radius=rho, mse=mse)


def _number(objective: Objective, value: float | None) -> str:
    name = "the steady-state MSE" if objective == "min_variance" else "ρ(S)"
    return f"{name} = {value:.3g}" if value is not None else f"{name} unknown"


def _essential_sentence(removals: list[CandidateResult]) -> str:
    judged = [r for r in removals if r.outcome is not Outcome.CANCELLED]
    essential = [r.change for r in judged if r.outcome is not Outcome.FEASIBLE]
    spare = [r.change for r in judged if r.outcome is Outcome.FEASIBLE]

    def names(changes: list[Change]) -> str:
        return "; ".join(describe(c).removeprefix("removing ") for c in changes) or "none"

    return f" Essential (removing it loses the design): {names(essential)}. Not essential: {names(spare)}."


def summarise(base: Figures | None, results: list[CandidateResult], objective: Objective) -> str:
    """The best single change and what it buys against the base, then, for removals, what is essential.

    ``results`` must be ranked (:func:`rank`).
    """
    if not results:
        return "No candidate has finished yet."
    top = results[0]
    feasible = [r for r in results if r.outcome is Outcome.FEASIBLE]
    base_feasible = base is not None and base.outcome is Outcome.FEASIBLE
    base_figure = figure_of(base, objective) if base is not None else None
    of = f"{len(feasible)} of {len(results)} candidate(s) give verified gains."
    if top.outcome is not Outcome.FEASIBLE:
        base_text = f" (the base: {base.outcome.value})" if base is not None else ""
        sentence = f"No single change among the {len(results)} gives verified gains{base_text}."
    else:
        what, figure = describe(top.change), figure_of(top, objective)
        what = what[0].upper() + what[1:]
        if base is None:
            sentence = f"{what} ranks first: {_number(objective, figure)}. {of}"
        elif not base_feasible:
            base_text = f"the base: {base.outcome.value}"
            sentence = f"{what} makes the design feasible: {_number(objective, figure)} ({base_text}). {of}"
        elif figure is not None and base_figure is not None and figure < base_figure * (1 - NOTABLE):
            before = _number(objective, base_figure).replace(" = ", " from ")
            sentence = f"{what} improves {before} to {figure:.3g}. {of}"
        elif top.change.kind.startswith("remove"):
            sentence = f"{what} keeps the design feasible: {_number(objective, figure)}. {of}"
        else:
            sentence = f"No single change improves notably on the base ({_number(objective, base_figure)}). {of}"
    removals = [r for r in results if r.change.kind.startswith("remove")]
    if removals:
        if base_feasible:
            sentence += _essential_sentence(removals)
        elif base is not None:
            sentence += " The base design has no verified gains, so no removal can be judged essential."
    return sentence


def study_document(
    objective: Objective,
    base: Figures | None,
    results: Iterable[CandidateResult],
    *,
    total: int,
    status: Status,
) -> StudyDocument:
    """Rank the results so far and write the document; a service may call it after every candidate.

    ``results`` must come in the order of the changes requested: ties keep that order.
    """
    ranked = rank(results, objective)
    best = ranked[0] if ranked and ranked[0].outcome is Outcome.FEASIBLE else None
    return StudyDocument(
        status=status,
        objective=objective,
        progress=Progress(done=len(ranked), total=total),
        base=base,
        results=ranked,
        best=best,
        summary=summarise(base, ranked, objective),
    )


def prepare(problem: Problem, objective: Objective, limits: Limits | None = None) -> Problem:
    """The base problem with the study's objective, checked as a design would check it.

    Raises
    ------
    ProblemError
        For an unknown objective (field ``objective``) or options a design refuses.
    """
    if objective not in OBJECTIVES:
        raise ProblemError([FieldError("objective", f"objective '{objective}' is not one of {', '.join(OBJECTIVES)}")])
    prepared = problem.with_options(problem.options.model_copy(update={"objective": objective}))
    if errors := prepared.design_errors(limits or Limits()):
        raise ProblemError(errors)
    return prepared


# --- the local pool ------------------------------------------------------------------

BASE = -1  # the index the base problem's answer comes with
_worker_problem: Problem | None = None
_worker_limits: Limits | None = None


def _start_worker(document: dict[str, Any], limits: Limits | None) -> None:
    # Each worker parses the base once; a task then carries only its change.
    global _worker_problem, _worker_limits
    _worker_problem, _worker_limits = parse_problem(document, limits), limits


def _worker_candidate(change: dict[str, Any], keep: bool) -> CandidateResult:
    assert _worker_problem is not None
    return run_candidate(_worker_problem, CHANGE.validate_python(change), limits=_worker_limits, keep=keep)


def _worker_base() -> Figures:
    assert _worker_problem is not None
    return design_base(_worker_problem, limits=_worker_limits)


def _pooled(
    problem: Problem,
    changes: list[Change],
    workers: int,
    limits: Limits | None,
    should_stop: Callable[[], bool],
    keep: bool,
) -> Iterator[tuple[int, Figures | CandidateResult]]:
    """Yield (index into ``changes``, answer) as candidates finish; the base's figures come with BASE.

    At most two tasks per worker are in flight, so candidates' results exist only
    once they are done and a long list is never all submitted at once.
    """
    # Workers start from a fresh interpreter (forkserver), never a fork of this process:
    # a fork taken while solver or BLAS threads hold locks can hang for ever.
    context = multiprocessing.get_context("forkserver")
    setup = {"initializer": _start_worker, "initargs": (problem_to_document(problem), limits)}
    with ProcessPoolExecutor(workers, mp_context=context, **setup) as pool:
        position: dict[Future, int] = {pool.submit(_worker_base): BASE}
        pending = set(position)
        queue = enumerate(changes)
        exhausted = False
        while pending or not exhausted:
            while not exhausted and len(pending) < 2 * workers and not should_stop():
                item = next(queue, None)
                if item is None:
                    exhausted = True
                else:
                    future = pool.submit(_worker_candidate, item[1].model_dump(), keep)
                    position[future] = item[0]
                    pending.add(future)
            if should_stop():
                exhausted = True
                for future in pending:
                    future.cancel()
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                index = position.pop(future)
                if not future.cancelled():
                    yield index, future.result()


def _in_process(
    problem: Problem, changes: list[Change], limits: Limits | None, should_stop: Callable[[], bool], keep: bool
) -> Iterator[tuple[int, Figures | CandidateResult]]:
    yield BASE, design_base(problem, should_stop=should_stop, limits=limits)
    for index, change in enumerate(changes):
        if should_stop():
            return
        yield index, run_candidate(problem, change, should_stop=should_stop, limits=limits, keep=keep)


def study(
    problem: Problem,
    changes: ChangeRequest,
    objective: Objective = "feasible",
    *,
    workers: int = 1,
    on_result: Callable[[CandidateResult, Progress], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    limits: Limits | None = None,
    keep_results: bool = True,
) -> StudyDocument:
    """Design ``problem`` and one candidate per change; rank them and say which change is best.

    Parameters
    ----------
    problem : Problem
        The base; its options (start, lyapunov, noise, ...) apply to every candidate,
        with ``options.objective`` set to ``objective``.
    changes : list
        Kind names ("add_edge", "add_sensor", "remove_edge", "remove_sensor"; "add-edge"
        and the like too) and/or explicit changes (:mod:`dse_engine.studies.changes`).
    objective : "feasible", "fastest" or "min_variance"
        Also what candidates are ranked by: ρ(S), or the total steady-state MSE.
    workers : int
        1 designs in this process; more use a process pool of that size (forkserver:
        as with spawn, a calling script needs its ``if __name__ == "__main__":`` guard).
    on_result : callable, optional
        Called with each candidate's answer and the progress as soon as it is known.
    should_stop : callable, optional
        Polled between candidates (and by the designs run in this process); True
        ends the study as ``cancelled`` with the results so far.
    keep_results : bool
        Keep each candidate's RESULT.json (gains included) in its ``result``; False
        keeps only the figures and messages.

    Raises
    ------
    ProblemError
        When a change is invalid (fields ``changes[k]...``) or the objective cannot run.
    """
    base_problem = prepare(problem, objective, limits)
    chosen = candidate_changes(base_problem, changes)
    stop = should_stop or (lambda: False)
    answers = (
        _pooled(base_problem, chosen, workers, limits, stop, keep_results)
        if workers > 1
        else _in_process(base_problem, chosen, limits, stop, keep_results)
    )
    base: Figures | None = None
    finished: dict[int, CandidateResult] = {}
    for index, answer in answers:
        if isinstance(answer, Figures):
            base = answer
            continue
        finished[index] = answer
        if on_result is not None:
            on_result(answer, Progress(done=len(finished), total=len(chosen)))
    results = [finished[index] for index in sorted(finished)]  # input order, which breaks ties in rank
    stopped = len(results) < len(chosen) or any(r.outcome is Outcome.CANCELLED for r in results)
    return study_document(objective, base, results, total=len(chosen), status="cancelled" if stopped else "succeeded")
