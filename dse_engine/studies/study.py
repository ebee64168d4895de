"""A study: one design per single change of a problem, ranked — which edge or sensor to add, which may go.

The trilemma of the paper says feasibility can be bought with connectivity (an edge)
or with observability (a sensor row). :func:`study` tries each change of a list
(:mod:`dse_engine.studies.changes`) as its own design problem:

1. the candidate first goes through :func:`dse_engine.analyze`; one that cannot work
   (a source component not jointly detectable) is answered at once, with no SDP;
2. the others are designed with the study's objective and verified as usual;
3. every answer carries the candidate's design-independent :func:`floors` (information floor
   with noise, rate floor, loss floor), screened-out candidates too;
4. results are ranked (:func:`rank`: verified gains first, then the objective's own figure —
   none for ``feasible``, whose ρ(S) is an artefact of the solver — then the floors) and summed
   up in words (:func:`summarise`); each finished candidate makes a line for a terminal
   (:func:`dse_engine.studies.wording.progress_line`).

The pieces are separate so that a service can run each candidate as an ordinary
queued design and rebuild the document as results arrive::

    changes = candidate_changes(problem, ["add_edge"])
    for change in changes:
        candidate = apply_change(problem, change)
        answer = screen(candidate, change)  # a CandidateResult, or None: design it
        ...
    CandidateResult.from_document(change, result_json, floors(candidate), design_id=...)
    study_document(objective, base, results, total=len(changes), status="running", lossy=has_link_loss(problem))

:func:`study` does it all in this process, or over a process pool.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Literal, Self, get_args

from pydantic import BaseModel, ConfigDict, Field, model_serializer

from dse_engine.checks.analysis import analyze
from dse_engine.checks.information_floor import InformationFloorError, information_floor_mse
from dse_engine.checks.loss import loss_floor
from dse_engine.checks.performance import rate_floor
from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.document import parse_problem, problem_to_document
from dse_engine.model.limits import ProblemLimits
from dse_engine.model.options import Objective
from dse_engine.model.problem import Problem
from dse_engine.studies.changes import CHANGE, Change, ChangeRequest, apply_change, candidate_changes
from dse_engine.studies.wording import describe, floors_text, number, times
from dse_engine.synthesis.design import design
from dse_engine.synthesis.ladder import DesignLimits, loss_floor_refusal, refusals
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


class Floors(BaseModel):
    """What the candidate's network and sensors allow, whatever the gains: no design can do better."""

    model_config = ConfigDict(frozen=True)

    information_floor: float | None = Field(
        None,
        description="Σ_i of information_floor_mse, the least total steady-state MSE (summed over nodes, as `mse`)"
        " of any estimator with the observer's timing; null without noise or with no finite floor (see `note`).",
    )
    information_floor_mse: dict[str, float] | None = Field(
        None, description="Per node, as a design's performance.information_floor_mse."
    )
    rate_floor: float = Field(
        description="Largest |λ| of the modes no sensor observes (0 when observable): no error decays faster."
    )
    loss_floor: float = Field(
        description="No gains are mean-square stable at this uniform loss probability per edge or above (1: none)."
    )
    note: str | None = Field(None, description="Why information_floor is null.")


def floors(problem: Problem) -> Floors:
    """The design-independent floors of ``problem``: one DARE per node for the information floor, with noise."""
    per_node, note = None, None
    if problem.noise is None:
        note = "no noise is given (options.noise)"
    else:
        try:
            per_node = information_floor_mse(problem, link_delay=problem.link_delays)
        except InformationFloorError as error:
            note = str(error)
    return Floors(
        information_floor=None if per_node is None else float(sum(per_node.values())),
        information_floor_mse=per_node,
        rate_floor=rate_floor(problem),
        loss_floor=loss_floor(problem),
        note=note,
    )


def _total(per_node: dict[str, float] | None) -> float | None:
    return float(sum(per_node.values())) if per_node else None


class Figures(BaseModel):
    """A problem's answer in a study: the outcome, its design's figures and the problem's floors.

    ρ(S) is the verified one (for not_found too: how far the last gains got).
    """

    model_config = ConfigDict(frozen=True)

    outcome: Outcome
    spectral_radius: float | None = None
    mse: float | None = Field(None, description="Σ_i E‖x − x̂_i‖² in steady state (exact); with noise only.")
    loss_margin: float | None = Field(
        None, description="The design's performance.loss_margin: the largest uniform loss rate it stays stable at."
    )
    lossy_mse: float | None = Field(
        None, description="Σ_i of performance.lossy_steady_state_mse; with noise and options.link_loss only."
    )
    floors: Floors | None = Field(None, description="What the problem allows whatever the gains; null if not computed.")

    @classmethod
    def read(cls, document: dict[str, Any], problem_floors: Floors | None, **fields: Any) -> Self:
        """The figures of a RESULT.json (None where it has none) with the problem's floors."""
        verification = document.get("verification") or {}
        performance = document.get("performance") or {}
        return cls(
            outcome=Outcome(document["outcome"]),
            spectral_radius=verification.get("spectral_radius", performance.get("spectral_radius")),
            mse=_total(performance.get("steady_state_mse")),
            loss_margin=performance.get("loss_margin"),
            lossy_mse=_total(performance.get("lossy_steady_state_mse")),
            floors=problem_floors,
            **fields,
        )


class CandidateResult(Figures):
    """One candidate's answer. ``design_id`` (service) and ``result`` (local RESULT.json) appear when set."""

    change: Change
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
        cls,
        change: Change,
        document: dict[str, Any],
        problem_floors: Floors | None,
        *,
        design_id: int | None = None,
        keep: bool = False,
    ) -> CandidateResult:
        """The answer read from the candidate's RESULT.json; ``keep`` stores that document in ``result``."""
        return cls.read(
            document,
            problem_floors,
            change=change,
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
    ranked_by: str = Field(description="What orders the results, in words.")
    progress: Progress
    base: Figures | None = None
    results: list[CandidateResult] = Field(description="Ranked: best first.")
    best: CandidateResult | None = Field(None, description="The top result when its gains are verified, else null.")
    summary: str


# --- ranking -------------------------------------------------------------------------


def objective_figure(result: Figures, objective: Objective, lossy: bool) -> tuple[str, float | None, bool]:
    """(name, value, larger is better) of the figure the objective ranks by; no figure for feasible.

    ``lossy``: the problem's options carry a link_loss, which every design is made for; then
    min_variance ranks by the lossy MSE and fastest by the loss margin (a mean-square decay rate
    is certified, but ρ(S) is the lossless one).
    """
    if objective == "min_variance":
        if lossy:
            return "the lossy steady-state MSE", result.lossy_mse, False
        return "the steady-state MSE", result.mse, False
    if objective == "fastest":
        return ("the loss margin", result.loss_margin, True) if lossy else ("ρ(S)", result.spectral_radius, False)
    return ("", None, False)


def floor_key(result: Figures) -> tuple[float, float, float]:
    """The floors as a key, best first: information floor (none: last), rate floor, loss floor (higher is better).

    Without noise no candidate has an information floor, so the rate floor decides.
    """
    floor = result.floors
    if floor is None:
        return math.inf, math.inf, math.inf
    information = math.inf if floor.information_floor is None else floor.information_floor
    return information, floor.rate_floor, -floor.loss_floor


def ranked_by(objective: Objective, lossy: bool) -> str:
    """The ranking in words, for the document."""
    name, _, larger = objective_figure(Figures(outcome=Outcome.FEASIBLE), objective, lossy)
    figure = f"{name} ({'largest' if larger else 'smallest'} first), then " if name else ""
    return (
        f"verified gains first, then {figure}the design-independent floors: the information floor (with noise),"
        " the rate floor, the loss floor (largest first); ties in the order asked"
    )


def rank(results: Iterable[CandidateResult], objective: Objective, *, lossy: bool = False) -> list[CandidateResult]:
    """Outcome first (verified gains above everything), then the objective's figure, then the floors.

    ``feasible`` ranks by the floors alone: the ρ(S) of a feasibility design is whatever the
    solver returned, not something the change buys. Ties keep input order.
    """

    def key(result: CandidateResult) -> tuple[float, ...]:
        _, figure, larger = objective_figure(result, objective, lossy)
        value = math.inf if figure is None else -figure if larger else figure
        return OUTCOME_ORDER[result.outcome], value, *floor_key(result)

    return sorted(results, key=key)  # sorted is stable


def screen(candidate: Problem, change: Change) -> CandidateResult | None:
    """The answer without any SDP when the analysis shows no observer can exist, or options.link_loss is at or
    above the loss floor (no gains can be mean-square stable there), else None; floors included."""
    analysis = analyze(candidate)
    if not analysis.necessary_conditions_hold:
        return CandidateResult(
            change=change, outcome=Outcome.NOT_DETECTABLE, message=analysis.findings[0], floors=floors(candidate)
        )
    if (refusal := loss_floor_refusal(candidate)) is not None:  # a design refuses it: no gains can work there
        message = f"Not designed: {refusal.message}."
        return CandidateResult(change=change, outcome=Outcome.NOT_FOUND, message=message, floors=floors(candidate))
    return None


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
    limits: ProblemLimits | None = None,
    design_limits: DesignLimits | None = None,
    keep: bool = True,
) -> CandidateResult:
    """Screen and design one candidate in this process; with ``keep`` the answer holds its RESULT.json."""
    candidate = apply_change(problem, change, limits)
    screened = screen(candidate, change)
    if screened is not None:
        return screened
    result = design(candidate, should_stop=should_stop, limits=design_limits)
    return CandidateResult.from_document(change, result_document(result, candidate), floors(candidate), keep=keep)


def design_base(
    problem: Problem, *, should_stop: Callable[[], bool] | None = None, design_limits: DesignLimits | None = None
) -> Figures:
    """The base problem's figures, from a design like any candidate's."""
    result = design(problem, should_stop=should_stop, limits=design_limits)
    return Figures.read(result_document(result, problem), floors(problem))


def _changed(before: float, after: float) -> bool:
    return abs(after - before) > NOTABLE * max(abs(before), abs(after))


def floor_changes(base: Floors | None, top: Floors | None) -> tuple[list[str], list[str]]:
    """What a change does to the floors, in words: (what gets better, what gets worse).

    Lower information and rate floors are better, a higher loss floor is; changes within NOTABLE are left out.
    """
    if base is None or top is None:
        return [], []
    better: list[str] = []
    worse: list[str] = []
    before, after = base.information_floor, top.information_floor
    if before is not None and after is not None and _changed(before, after):
        ratio = max(before, after) / min(before, after)
        # a factor from 2 on, a percentage below: '1×' would hide a change that is there
        by = times(ratio) if ratio >= 2 else f"by {number(100 * abs(after - before) / before)} %"
        span = f"({number(before)} → {number(after)})"
        if after < before:
            better.append(f"lowers the information floor {by} {span}")
        else:
            worse.append(f"raises the information floor {by} {span}")
    elif before is not None and after is None:
        worse.append("leaves no finite information floor")
    elif before is None and after is not None:
        better.append(f"gives a finite information floor ({number(after)})")
    span = f"from {number(base.rate_floor)} to {number(top.rate_floor)}"
    if _changed(base.rate_floor, top.rate_floor):
        (better if top.rate_floor < base.rate_floor else worse).append(
            f"{'lowers' if top.rate_floor < base.rate_floor else 'raises'} the rate floor {span}"
        )
    span = f"from {number(base.loss_floor)} to {number(top.loss_floor)}"
    if _changed(base.loss_floor, top.loss_floor):
        (better if top.loss_floor > base.loss_floor else worse).append(
            f"{'raises' if top.loss_floor > base.loss_floor else 'lowers'} the loss floor {span}"
        )
    return better, worse


def _essential_sentence(removals: list[CandidateResult]) -> str:
    judged = [r for r in removals if r.outcome is not Outcome.CANCELLED]
    essential = [r.change for r in judged if r.outcome is not Outcome.FEASIBLE]
    spare = [r.change for r in judged if r.outcome is Outcome.FEASIBLE]

    def names(changes: list[Change]) -> str:
        return "; ".join(describe(c).removeprefix("removing ") for c in changes) or "none"

    return f" Essential (removing it loses the design): {names(essential)}. Not essential: {names(spare)}."


def summarise(
    base: Figures | None, results: list[CandidateResult], objective: Objective, *, lossy: bool = False
) -> str:
    """The best single change, what it buys against the base and what it does to the floors; then, for removals,
    what is essential.

    ``results`` must be ranked (:func:`rank`). For ``feasible`` what a change buys is a lower floor: the ρ(S)
    of a feasibility design says nothing about the change.
    """
    if not results:
        return "No candidate has finished yet."
    top = results[0]
    feasible = [r for r in results if r.outcome is Outcome.FEASIBLE]
    base_feasible = base is not None and base.outcome is Outcome.FEASIBLE
    of = f"{len(feasible)} of {len(results)} candidate(s) give verified gains."
    if top.outcome is not Outcome.FEASIBLE:
        base_text = f" (the base: {base.outcome.value})" if base is not None else ""
        sentence = f"No single change among the {len(results)} gives verified gains{base_text}. {of}"
    else:
        what = describe(top.change)
        what = what[0].upper() + what[1:]
        name, figure, larger = objective_figure(top, objective, lossy)
        figure_text = (f": {name} = {number(figure)}" if figure is not None else f": {name} unknown") if name else ""
        better, worse = floor_changes(base.floors if base is not None else None, top.floors)
        if base is None:
            sentence = f"{what} ranks first{figure_text}"
        elif not base_feasible:
            sentence = f"{what} makes the design feasible{figure_text} (the base: {base.outcome.value})"
        else:
            _, base_figure, _ = objective_figure(base, objective, lossy)
            improves = (
                figure is not None
                and base_figure is not None
                and (figure > base_figure if larger else figure < base_figure)
                and _changed(base_figure, figure)
            )
            if improves:
                sentence = f"{what} improves {name} from {number(base_figure)} to {number(figure)}"  # type: ignore[arg-type]
            elif objective == "feasible" and better:  # the floors are what a feasible study ranks by
                sentence, better = f"{what} " + " and ".join(better), []
            elif top.change.kind.startswith("remove"):
                kept = f" ({name} = {number(figure)})" if figure is not None else ""
                if figure is not None and base_figure is not None:
                    kept = f" ({name} {number(base_figure)} → {number(figure)})"
                sentence = f"{what} keeps a verified design{kept}"
                if not better and not worse and top.floors is not None:
                    sentence += f" and the base's floors ({', '.join(floors_text(top.floors))})"
            else:
                if name:
                    base_text = f"{name} = {number(base_figure)}" if base_figure is not None else f"{name} unknown"
                else:
                    base_text = ", ".join(floors_text(base.floors)) or "no floors known"
                sentence, better, worse = f"No single change improves notably on the base ({base_text})", [], []
        if better:
            sentence += " and " + " and ".join(better)
        if worse:
            sentence += " but " + " and ".join(worse)
        sentence += f". {of}"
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
    lossy: bool = False,
) -> StudyDocument:
    """Rank the results so far and write the document; a service may call it after every candidate.

    ``results`` must come in the order of the changes requested: ties keep that order. ``lossy``: the
    problem's options carry a link_loss (:func:`has_link_loss`).
    """
    ranked = rank(results, objective, lossy=lossy)
    best = ranked[0] if ranked and ranked[0].outcome is Outcome.FEASIBLE else None
    return StudyDocument(
        status=status,
        objective=objective,
        ranked_by=ranked_by(objective, lossy),
        progress=Progress(done=len(ranked), total=total),
        base=base,
        results=ranked,
        best=best,
        summary=summarise(base, ranked, objective, lossy=lossy),
    )


def has_link_loss(problem: Problem) -> bool:
    """Whether options.link_loss is given (zeros included): every design is then made for it and the study ranks
    by the lossy figures. :attr:`Problem.loses_messages` is the other test: some edge's probability above 0."""
    return problem.options.link_loss is not None


def prepare(problem: Problem, objective: Objective, design_limits: DesignLimits | None = None) -> Problem:
    """The base problem with the study's objective, checked as a design would check it.

    Raises
    ------
    ProblemError
        For an unknown objective (field ``objective``) or options a design refuses.
    """
    if objective not in OBJECTIVES:
        raise ProblemError([FieldError("objective", f"objective '{objective}' is not one of {', '.join(OBJECTIVES)}")])
    prepared = problem.with_options(problem.options.model_copy(update={"objective": objective}))
    if errors := refusals(prepared, design_limits):
        raise ProblemError(errors)
    return prepared


# --- the local pool ------------------------------------------------------------------

BASE = -1  # the index the base problem's answer comes with
_worker_problem: Problem | None = None
_worker_limits: tuple[ProblemLimits | None, DesignLimits | None] = (None, None)


def _start_worker(document: dict[str, Any], limits: ProblemLimits | None, design_limits: DesignLimits | None) -> None:
    # Each worker parses the base once; a task then carries only its change.
    global _worker_problem, _worker_limits
    _worker_problem, _worker_limits = parse_problem(document, limits), (limits, design_limits)


def _worker_candidate(change: dict[str, Any], keep: bool) -> CandidateResult:
    assert _worker_problem is not None
    limits, design_limits = _worker_limits
    change_made = CHANGE.validate_python(change)
    return run_candidate(_worker_problem, change_made, limits=limits, design_limits=design_limits, keep=keep)


def _worker_base() -> Figures:
    assert _worker_problem is not None
    return design_base(_worker_problem, design_limits=_worker_limits[1])


def _pooled(
    problem: Problem,
    changes: list[Change],
    workers: int,
    limits: ProblemLimits | None,
    design_limits: DesignLimits | None,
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
    setup = {"initializer": _start_worker, "initargs": (problem_to_document(problem), limits, design_limits)}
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
    problem: Problem,
    changes: list[Change],
    limits: ProblemLimits | None,
    design_limits: DesignLimits | None,
    should_stop: Callable[[], bool],
    keep: bool,
) -> Iterator[tuple[int, Figures | CandidateResult]]:
    yield BASE, design_base(problem, should_stop=should_stop, design_limits=design_limits)
    for index, change in enumerate(changes):
        if should_stop():
            return
        yield (
            index,
            run_candidate(
                problem, change, should_stop=should_stop, limits=limits, design_limits=design_limits, keep=keep
            ),
        )


def study(
    problem: Problem,
    changes: ChangeRequest,
    objective: Objective = "feasible",
    *,
    workers: int = 1,
    on_result: Callable[[CandidateResult, Progress], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    limits: ProblemLimits | None = None,
    design_limits: DesignLimits | None = None,
    keep_results: bool = True,
) -> StudyDocument:
    """Design ``problem`` and one candidate per change; rank them and say which change is best.

    Parameters
    ----------
    problem : Problem
        The base; its options (start, lyapunov, noise, ...) apply to every candidate,
        with ``options.objective`` set to ``objective``.
    changes : list
        Kind names ("add_edge", "add_sensor", "remove_edge", "remove_sensor", "punctual_edge",
        "reliable_edge"; "add-edge"
        and the like too) and/or explicit changes (:mod:`dse_engine.studies.changes`).
    objective : "feasible", "fastest" or "min_variance"
        Also what candidates are ranked by (:func:`rank`): the floors for feasible, ρ(S) for
        fastest, the total steady-state MSE for min_variance (with options.link_loss: the
        loss margin, the lossy MSE).
    workers : int
        1 designs in this process; more use a process pool of that size (forkserver:
        as with spawn, a calling script needs its ``if __name__ == "__main__":`` guard).
    on_result : callable, optional
        Called with each candidate's answer and the progress as soon as it is known.
    should_stop : callable, optional
        Polled between candidates (and by the designs run in this process); True
        ends the study as ``cancelled`` with the results so far.
    limits : ProblemLimits, optional
        The size limits each candidate problem is built under.
    design_limits : DesignLimits, optional
        The routing limits of every design (:func:`dse_engine.synthesis.ladder.plan`).
    keep_results : bool
        Keep each candidate's RESULT.json (gains included) in its ``result``; False
        keeps only the figures and messages.

    Raises
    ------
    ProblemError
        When a change is invalid (fields ``changes[k]...``) or the objective cannot run.
    """
    base_problem = prepare(problem, objective, design_limits)
    chosen = candidate_changes(base_problem, changes)
    stop = should_stop or (lambda: False)
    answers = (
        _pooled(base_problem, chosen, workers, limits, design_limits, stop, keep_results)
        if workers > 1
        else _in_process(base_problem, chosen, limits, design_limits, stop, keep_results)
    )
    base: Figures | None = None
    finished: dict[int, CandidateResult] = {}
    for index, answer in answers:
        if not isinstance(answer, CandidateResult):  # index BASE
            base = answer
            continue
        finished[index] = answer
        if on_result is not None:
            on_result(answer, Progress(done=len(finished), total=len(chosen)))
    results = [finished[index] for index in sorted(finished)]  # input order, which breaks ties in rank
    stopped = len(results) < len(chosen) or any(r.outcome is Outcome.CANCELLED for r in results)
    status: Status = "cancelled" if stopped else "succeeded"
    return study_document(objective, base, results, total=len(chosen), status=status, lossy=has_link_loss(base_problem))
