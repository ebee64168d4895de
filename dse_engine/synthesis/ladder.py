"""The design ladder: which programs :func:`dse_engine.design` runs, in which order, and why.

:func:`plan` is pure (numpy-free arithmetic on the problem's sizes and options; no SDP is built
or solved). Its rungs are executable: each names the action that runs it (a function of a stage module,
:data:`dse_engine.synthesis.design.STAGE_MODULES`) and the condition under which it runs, a test on the run's
:class:`~dse_engine.synthesis.state.DesignState`. :func:`dse_engine.design` runs each rung whose condition
holds, in the plan's order, and :meth:`~dse_engine.synthesis.run.DesignRun.record` refuses a history row
of another program than the running rung's, so the plan and the execution cannot disagree. Every
order, routing rule and size threshold lives here:

- ``lyapunov: factor_width``, and ``auto`` above ``limits.max_block_diagonal_stacked_states``: only the
  block factor-width-two certificate (:mod:`dse_engine.synthesis.scalable`); its answer is final.
- ``auto`` with objective ``feasible`` from N·n_x = :data:`FACTOR_WIDTH_FROM` on: the factor-width
  certificate first (it costs a fraction of the block-diagonal SDP), the block-diagonal programs if
  it gives no verified gains.
- ``fastest`` and ``min_variance`` (and a required ``rate``): the block-diagonal programs
  (:mod:`dse_engine.synthesis.fastest`: the rate descent on the margin program; with lost messages, or where
  the descent certifies nothing, the robust start and the bisection; :mod:`dse_engine.synthesis.min_variance`:
  the robust start, then the min-variance SDPs).
- ``feasible`` otherwise: Algorithm 1 (full Q) where it is affordable (N·n_x ≤
  ``limits.max_full_stacked_states``), the block-diagonal design where not, or when asked for.

- ``auto`` without lost messages or a required rate, ``min_variance`` from N·n_x = :data:`BLUE_FROM` and the default
  design from N·n_x = :data:`FACTOR_WIDTH_FROM` with n_x ≥ :data:`BLUE_STATES_FROM`: first the fixed point of the
  best linear unbiased combination (:mod:`dse_engine.synthesis.blue`, no SDP), kept if its gains verify; the SDPs
  above only if they do not; the open-loop start (stable plants; for ``min_variance`` before the SDPs, for the
  default design after them); then, for ``min_variance``, the descent on the exact MSE from what is kept.
- every rung carries its estimated memory and time (:mod:`dse_engine.synthesis.footprint`); one above
  ``limits.memory_budget_mb`` is skipped (a history row says why), and :func:`refusals` refuses a problem none of
  whose gain-finding rungs fits.
- with lost messages (options.link_loss, some p > 0): the lossy block-diagonal programs of every objective
  (full cone; no factor-width certificate, no Algorithm 1, no ρ(S) polish), each rung's reason saying so; under
  bursty loss, min_variance then descends the exact MSE of the Markov jump error system (up to
  :data:`MARKOV_DESCENT_UNKNOWNS`), and fastest and options.rate are refused.
- with bursty loss (a Gilbert–Elliott chain with memory on some edge), objective feasible: if neither the lossy
  programs (at each edge's mean loss) nor the default design gave gains the exact Markov test accepts, the
  mode-coupled program (:mod:`dse_engine.synthesis.markov_program`), up to :data:`MARKOV_MAX_MODE_EDGES` bursty
  edges and :data:`MARKOV_MAX_ENTRIES` entries of its mode LMIs (skipped beyond, its row saying why).

A rung whose ``reason`` starts with "if" runs only when the rungs before it gave no answer (its ``when``).
To add a rung: one entry here (its program, reason, condition and action) and the action in its stage module.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.limits import DEFAULT_MEMORY_BUDGET_MB, SizeLimits
from dse_engine.model.options import DesignOptions
from dse_engine.model.problem import Problem
from dse_engine.synthesis.footprint import Footprint, estimate, format_memory

if TYPE_CHECKING:
    from dse_engine.synthesis.state import DesignState

FACTOR_WIDTH_FROM = 100  # N·n_x from which auto tries the factor-width certificate first (feasible)
COARSE_FROM = 100  # N·n_x from which one SDP takes tens of seconds (80 s on the 10×10 ring): at most 4 steps
POLISH_MAX_STACKED = 100  # N·n_x up to which the ρ(S) polish runs (it needs eigenvectors of S per step)
DESCENT_ITERATIONS = 1500  # the MSE descent's budget: BFGS iterations, …
DESCENT_EVALUATIONS = 10000  # … and evaluations of the MSE and its gradient (two Stein solves of size N·n_x each)
# Above N·n_x = 100 an evaluation costs about (N·n_x)³ flops several times over (one real Schur form, products):
# the budget of evaluations is DESCENT_WORK / (N·n_x)³, at most DESCENT_EVALUATIONS: 39 at N·n_x = 800, about a
# minute (70 evaluations, two minutes, lowered the fixed point's MSE by 0.06 % on the 20-agent ring). No descent
# above DESCENT_MAX_STACKED, where the budget falls below 30 evaluations: on 100 nodes × 10 states 20 of them
# (two and a half minutes) did not lower the factor-width SDP's MSE at all, and 36 by 0.006 %.
DESCENT_WORK = 2e10
DESCENT_MAX_STACKED = 870
# From this N·n_x on, min_variance (lossless, no required rate, lyapunov auto) starts from the fixed point of the
# best linear unbiased combination (no SDP; synthesis/blue.py) and runs an SDP only if its gains do not verify:
# the block-diagonal min-variance SDP passes 9 GB at N·n_x = 200.
BLUE_FROM = 101
# The default design does the same from FACTOR_WIDTH_FROM on where the nodes carry this many states or more: the
# factor-width SDP's blocks are 2·n_x square, and at 20 nodes × 40 states it passed 12 GB.
BLUE_STATES_FROM = 20
BLUE_ITERATIONS = 1000  # the recursion's budget (it converged within 50–130 steps on relative-measurement rings)
DESCENT_TOLERANCE = 1e-6  # its stopping rule: the relative gradient norm ‖∇J‖·‖θ‖/J
# ρ(S) the MSE descent may reach unless its start is above (variance_descent), in order: where the gains at the
# first fail the independent verification (X − SᵀXS ⪰ δI not resolved in floating point), the descent is run
# again under the next (without options.rate).
DESCENT_RADII = (0.999, 0.99)
DESCENT_RADIUS = DESCENT_RADII[0]
# Bursty loss (synthesis/markov_descent.py): the descent on the exact Markov MSE forms 𝓛 on the packed mode tuples up
# to this many unknowns, 2^K·d(d + 1)/2 (K bursty edges, d = N·n_x), and one LU factorisation per evaluation gives
# the stationary tuple and its adjoint; from gains that are not mean-square stable it first lowers ρ(𝓛) to this.
MARKOV_DESCENT_UNKNOWNS = 2000
MARKOV_STABLE_RADIUS = 0.98
# Its budget of evaluations is MARKOV_DESCENT_WORK / unknowns², at most DESCENT_EVALUATIONS: forming 𝓛 dominates an
# evaluation, 0.5 s at 1152 unknowns and 0.75–1 s at 1760 (one BLAS thread), so about two minutes at most.
MARKOV_DESCENT_WORK = 3e8
BISECTION_TOLERANCE = 0.02  # relative width of the final bracket on λ
LARGE_TOLERANCE = 0.1  # the same from COARSE_FROM on
BISECTION_STEPS = 8
LARGE_STEPS = 4
FACTOR_WIDTH_TOLERANCE = 0.05  # the factor-width bisection's relative bracket: every step is one large SDP
FACTOR_WIDTH_SOLVES = 12  # its most solves, λ = 1 included
BELOW_TARGET = 1 - 1e-3  # the robust start's rate programs ask for λ = target·(1 − 10⁻³): at 1, Q sits on the boundary
# Clarabel iterations of a min-variance SDP that the MSE descent follows: the paper's G_b and C4′ need 20–25,
# G_a's runs to the default 200 (2.7 s) without an answer, and the descent from the start reaches its floor;
# 40 leaves G_b and C4′ room and stops G_a's early.
MIN_VARIANCE_ITERATIONS = 40


@dataclass(frozen=True)
class DesignLimits(SizeLimits):
    """Where each program stops being affordable: the routing thresholds of :func:`plan` and :func:`refusals`
    (a problem's own size limits are :class:`~dse_engine.model.limits.ProblemLimits`); the service sets its own."""

    # Largest N·n_x for the full block-diagonal SDP (5–8 min and 1.2–2.5 GB at 400; out of memory at 1000).
    max_block_diagonal_stacked_states: int = 400
    # Largest N·n_x for lyapunov = "full": one CCL iteration there takes about 30 s and
    # 1.9 GB on 2 cores, and the cost grows like (N·n_x)^6 (benchmarks/design_benchmark.py).
    max_full_stacked_states: int = 40
    # The memory one design may use, in MB: a rung whose estimated peak is above it is not run.
    memory_budget_mb: int = DEFAULT_MEMORY_BUDGET_MB


class Program(StrEnum):
    """The programs a design runs, by the name of their history rows."""

    BLOCK_DIAGONAL = "block_diagonal"
    RATE_RETRY = "rate_retry"
    CONTINUATION = "continuation"
    MARGIN_RETRY = "margin_retry"
    SCS_RETRY = "scs_retry"
    RATE_DESCENT = "rate_descent"
    BISECTION = "bisection"
    BISECTION_RETRY = "bisection_retry"
    POLISH = "polish"
    MIN_VARIANCE = "min_variance"
    MIN_VARIANCE_RESCALED = "min_variance_rescaled"
    MIN_VARIANCE_SCS = "min_variance_scs"
    MIN_VARIANCE_DESCENT = "min_variance_descent"
    LMI_START = "lmi_start"
    CCL = "ccl"
    FACTOR_WIDTH = "factor_width"
    FACTOR_WIDTH_MIN_VARIANCE = "factor_width_min_variance"
    BLUE_START = "blue_start"
    OPEN_LOOP = "open_loop"
    LOSSLESS_DEFAULT = "lossless_default"
    MARKOV_PROGRAM = "markov_program"


class Stage(StrEnum):
    """A run of rungs toward one kind of answer; a stage's rungs are consecutive in the plan."""

    BLUE = "blue_start"  # the best linear unbiased combination's fixed point (dse_engine.synthesis.blue_start)
    FACTOR_WIDTH = "factor_width"  # the block factor-width-two certificate (dse_engine.synthesis.scalable)
    FEASIBLE = "feasible"  # the robust start alone (dse_engine.synthesis.robust_start)
    FASTEST = "fastest"  # dse_engine.synthesis.fastest
    MIN_VARIANCE = "min_variance"  # dse_engine.synthesis.min_variance
    ALGORITHM_1 = "algorithm_1"  # full Q (dse_engine.synthesis.algorithm)


# The result's ``start`` once a rung of the stage runs (Algorithm 1 names its own: block_diagonal or lmi).
STAGE_START: dict[Stage, str] = {
    Stage.BLUE: "blue_start",
    Stage.FACTOR_WIDTH: "factor_width",
    Stage.FEASIBLE: "block_diagonal",
    Stage.FASTEST: "block_diagonal",
    Stage.MIN_VARIANCE: "block_diagonal",
}

LyapunovShape = Literal["block_diagonal", "factor_width", "full"]  # the structure of the Q a rung's answer carries

Condition = Callable[["DesignState"], bool]


# --- conditions: when a rung runs, a test on the run's state (dse_engine.synthesis.state.DesignState) ----------


def always(state: DesignState) -> bool:
    return True


def nothing_kept(state: DesignState) -> bool:
    """No design is kept yet (the rungs before gave no verified gains)."""
    return state.kept is None


def start_open(state: DesignState) -> bool:
    """The robust start goes on: nothing kept, and no rung of it has ended it (verified or infeasible)."""
    return state.kept is None and state.start is None


def kept(state: DesignState) -> bool:
    """A design is kept: the rung improves on it, or adds a candidate to it."""
    return state.kept is not None


def started(state: DesignState) -> bool:
    """The robust start gave the kept point (fastest's bisection starts from it)."""
    return state.kept is not None and state.start is not None


def no_min_variance_design(state: DesignState) -> bool:
    """A start is kept but no min-variance SDP has given a verified design yet."""
    return state.kept is not None and not state.min_variance_found


def started_without_min_variance_design(state: DesignState) -> bool:
    """The robust start gave the kept point and no min-variance SDP has given a verified design yet."""
    return started(state) and not state.min_variance_found


def _run_by_an_earlier_rung(state: DesignState) -> bool:
    return False


@dataclass(frozen=True)
class Rung:
    """One program of the plan: its history-row name, the certificate its answer carries, why it is there, when it
    runs and what runs it.

    ``action`` names a function of a stage module, ``"<module>.<function>"``
    (:data:`dse_engine.synthesis.design.STAGE_MODULES`), called with the run's state and this rung; None for a
    program that an earlier rung runs and records itself (``records``: the bisection's retry). ``records`` are the
    history-row programs the action may write besides ``program``. ``settings`` are the figures the plan fixes
    for the action (a target rate, a bracket, a solver).
    """

    program: Program
    certificate: LyapunovShape
    reason: str
    stage: Stage
    action: str | None = None
    when: Condition = always
    records: tuple[Program, ...] = ()
    settings: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    footprint: Footprint | None = None  # its estimated peak memory and rough time (dse_engine.synthesis.footprint)
    skipped: str | None = None  # why it is not run: its estimate is above the design's memory budget

    def writes(self, program: Program | str) -> bool:
        """Whether a history row of ``program`` may be recorded while this rung runs."""
        return program == self.program or program in self.records

    @property
    def finds_gains(self) -> bool:
        """Whether it can find gains when no rung before it has (the others improve on a kept design)."""
        return self.action is not None and self.when in (always, nothing_kept, start_open)

    def to_dict(self) -> dict[str, Any]:
        footprint = self.footprint.to_dict() if self.footprint is not None else {"memory_mb": None, "seconds": None}
        return {
            "program": self.program.value,
            "certificate": self.certificate,
            "reason": self.reason,
            "stage": self.stage.value,
            **footprint,
            "skipped": self.skipped,
        }


# options.link_delay: the search on the delayed error system stabilises it to this ρ(Z) before its objective's turn.
DELAY_STABLE_RADIUS = 0.98


@dataclass(frozen=True)
class Plan:
    """The ordered rungs :func:`dse_engine.design` will try on a problem."""

    rungs: tuple[Rung, ...]
    stacked_states: int  # N·n_x
    objective: str
    lyapunov: str
    then: str | None = None  # what runs after the rungs (options.link_delay: the search on the delayed system)

    @property
    def stages(self) -> tuple[Stage, ...]:
        return tuple(dict.fromkeys(rung.stage for rung in self.rungs))

    @property
    def programs(self) -> tuple[Program, ...]:
        return tuple(rung.program for rung in self.rungs)

    def has(self, program: Program) -> bool:
        return program in self.programs

    @property
    def factor_width_final(self) -> bool:
        """Whether the factor-width answer is the design's answer (no block-diagonal program after it)."""
        return self.stages == (Stage.FACTOR_WIDTH,)

    def programs_of(self, stage: Stage, among: tuple[Program, ...]) -> tuple[Program, ...]:
        """The programs of ``stage``'s rungs that are among ``among``, in the plan's order (for messages)."""
        return tuple(rung.program for rung in self.rungs if rung.stage is stage and rung.program in among)

    def to_dict(self) -> dict[str, Any]:
        return {
            "stacked_states": self.stacked_states,
            "objective": self.objective,
            "lyapunov": self.lyapunov,
            "rungs": [rung.to_dict() for rung in self.rungs],
            "then": self.then,
        }

    def to_text(self) -> str:
        lines = [f"N·n_x = {self.stacked_states}, objective {self.objective}, lyapunov {self.lyapunov}:"]
        width = max(len(rung.program.value) for rung in self.rungs)
        for k, rung in enumerate(self.rungs, 1):
            cost = f"  ({rung.footprint.describe()})" if rung.footprint is not None else ""
            skipped = f"  SKIPPED: {rung.skipped}" if rung.skipped else ""
            lines.append(f"{k:>3}. {rung.program.value:<{width}}  [{rung.certificate}]  {rung.reason}{cost}{skipped}")
        if self.then:
            lines.append(f"then: {self.then}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()


def plan(problem: Problem, options: DesignOptions | None = None, limits: DesignLimits | None = None) -> Plan:
    """The rungs :func:`dse_engine.design` tries on ``problem`` (with ``options`` and ``limits`` as it takes them).

    Raises
    ------
    ProblemError
        When the options cannot be run on this problem (:func:`refusals`), as ``design`` does.
    """
    if options is not None:
        problem = problem.with_options(options)
    limits = limits or DesignLimits()
    if errors := refusals(problem, limits):
        raise ProblemError(errors)
    rungs = _rungs(problem, limits)
    _check_executable(rungs)
    then = None
    if problem.random_delays is not None:
        then = (
            "from the verified gains, candidates for the random delays (options.link_delay): those gains and the"
            " delay search's gains for every edge at its longest and at its most probable delay, each accepted only"
            " if the certificate of the random delays' second-moment map proves it mean-square stable; the lowest"
            " exact MSE (without noise, the smallest ρ) is kept, and verification and figures are the random"
            " delays'"
        )
    elif problem.link_delays is not None:
        search = {"feasible": "", "fastest": ", then lower ρ(Z)", "min_variance": ", then lower its exact MSE"}
        then = (
            "from the verified gains, a local search on the delayed error system (options.link_delay): BFGS on"
            f" ρ(Z) until ρ(Z) ≤ {DELAY_STABLE_RADIUS:g}{search[problem.options.objective]}; verification and"
            " figures are that system's"
        )
    return Plan(tuple(rungs), problem.stacked_states, problem.options.objective, problem.options.lyapunov, then)


def _rungs(problem: Problem, limits: DesignLimits) -> list[Rung]:
    """The rungs of the plan, each with its estimated footprint, skipped if that is above the memory budget."""
    rungs: list[Rung] = []
    for stage in _stages(problem, limits):
        rungs.extend(_STAGE_RUNGS[stage](problem, limits, rungs[-1].stage if rungs else None))
    if problem.loses_messages:  # every rung but those that meet the loss otherwise (their reasons say how)
        rungs = [
            rung if rung.program in WITHOUT_LOSSY_LMI else replace(rung, reason=rung.reason + LOSSY_REASON)
            for rung in rungs
        ]
    if rungs[0].program is Program.BLUE_START:
        rungs = _with_open_loop(rungs, problem.options.objective == "min_variance")
    return [
        _budgeted(replace(rung, footprint=estimate(problem, rung.program, rung.settings)), limits) for rung in rungs
    ]


def _with_open_loop(rungs: list[Rung], descends: bool) -> list[Rung]:
    """The open-loop start where the fixed point gave no verified gains: a stable plant always has this verified
    observer. For min_variance at once (the descent on the exact MSE starts from it: on chains of lightly damped
    oscillators, where the recursion diverges, it reached the information floor in 22 s where the SDPs' design took
    305 s and ended 0.4 % above it); for the default design last (it ignores the measurements, so an SDP's
    design, which does not, comes first)."""
    at = 1 if descends else len(rungs)
    open_loop = Rung(
        Program.OPEN_LOOP,
        "full",
        f"if {'the fixed point' if descends else 'still nothing'} gave no verified gains and ρ(A) < 1: the open-loop"
        " prediction (L_i = 0, M_ij = 0, W uniform: each node predicts the average of its neighbourhood's"
        " estimates), stable because the plant is; kept if it passes the independent verification",
        rungs[at - 1].stage,
        "blue_start.open_loop_start",
        nothing_kept,
    )
    after = [
        replace(rung, reason=rung.reason.replace(_AFTER[Stage.BLUE], "if neither gave verified gains: ", 1))
        for rung in rungs[at:]
    ]
    return [*rungs[:at], open_loop, *after]


def _budgeted(rung: Rung, limits: DesignLimits) -> Rung:
    """The rung, marked skipped when its estimated peak memory is above ``limits.memory_budget_mb`` (unless it is
    skipped already, for its size)."""
    if rung.skipped or rung.footprint is None or rung.footprint.memory_mb <= limits.memory_budget_mb:
        return rung
    return replace(rung, skipped=_over_budget(rung.footprint, limits))


def _over_budget(footprint: Footprint, limits: DesignLimits) -> str:
    return (
        f"estimated {format_memory(footprint.memory_mb)} > the design's memory budget of"
        f" {format_memory(limits.memory_budget_mb)}"
    )


def _check_executable(rungs: list[Rung]) -> None:
    """Each rung has an action, or an earlier rung of its stage runs and records it."""
    for k, rung in enumerate(rungs):
        if rung.action is None and not any(
            other.stage is rung.stage and rung.program in other.records for other in rungs[:k]
        ):
            raise AssertionError(f"no rung runs {rung.program.value}")


# the default design (solved without loss), bursty min_variance's descent and the mode-coupled program
WITHOUT_LOSSY_LMI = (Program.LOSSLESS_DEFAULT, Program.MIN_VARIANCE_DESCENT, Program.MARKOV_PROGRAM)
LOSSY_REASON = (
    "; lossy: the mean-square LMI at options.link_loss, its gains accepted only if mean-square stable by the"
    " exact second-moment test"
)


def _stages(problem: Problem, limits: DesignLimits) -> tuple[Stage, ...]:
    options, stacked = problem.options, problem.stacked_states
    if problem.loses_messages:  # only the block-diagonal programs have a lossy variant (refusals: their sizes)
        return ({"fastest": Stage.FASTEST, "min_variance": Stage.MIN_VARIANCE}.get(options.objective, Stage.FEASIBLE),)
    if options.lyapunov == "factor_width":
        return (Stage.FACTOR_WIDTH,)
    first: tuple[Stage, ...] = ()
    if options.lyapunov == "auto":
        if blue_first(problem):
            first = (Stage.BLUE,)  # then the SDPs as below, each only if nothing is kept
        if stacked > limits.max_block_diagonal_stacked_states:
            # no other SDP is affordable; min_variance's descent follows what the first stages kept
            return (
                *first,
                Stage.FACTOR_WIDTH,
                *((Stage.MIN_VARIANCE,) if first and options.objective == "min_variance" else ()),
            )
        # fastest and min_variance run on the less conservative block-diagonal programs wherever those are affordable.
        if options.objective == "feasible" and stacked >= FACTOR_WIDTH_FROM:
            first = (*first, Stage.FACTOR_WIDTH)
    if options.objective == "fastest":
        return (*first, Stage.FASTEST)
    if options.objective == "min_variance":
        return (*first, Stage.MIN_VARIANCE)
    affordable = stacked <= limits.max_full_stacked_states
    if options.rate is not None or options.lyapunov == "block_diagonal" or not affordable:
        return (*first, Stage.FEASIBLE)
    return (*first, Stage.ALGORITHM_1)


def blue_first(problem: Problem) -> bool:
    """Whether the plan starts from the best linear unbiased combination's fixed point (lyapunov auto): for
    min_variance from N·n_x = :data:`BLUE_FROM` on, for the default design from :data:`FACTOR_WIDTH_FROM` on
    with at least :data:`BLUE_STATES_FROM` states; without lost messages or a required rate (the recursion knows
    neither)."""
    options, stacked = problem.options, problem.stacked_states
    if problem.loses_messages or options.rate is not None or options.objective == "fastest":
        return False
    if options.objective == "min_variance":
        return stacked >= BLUE_FROM
    return stacked >= FACTOR_WIDTH_FROM and problem.n_states >= BLUE_STATES_FROM


def descent_evaluations(stacked_states: int) -> int:
    """The MSE descent's budget of evaluations at this N·n_x (:data:`DESCENT_WORK`)."""
    return int(min(DESCENT_EVALUATIONS, max(10, DESCENT_WORK / stacked_states**3)))  # 20 at N·n_x = 1000


def bisection_bracket(stacked_states: int) -> tuple[float, int]:
    """The relative tolerance and the most steps of the fastest block-diagonal design's rate search (the rate
    descent, or the bisection).

    Clarabel has no warm start and a solve costs the same at every λ (about 80 s at N·n_x = 400), so
    large problems get a coarser bracket.
    """
    if stacked_states >= COARSE_FROM:
        return LARGE_TOLERANCE, LARGE_STEPS
    return BISECTION_TOLERANCE, BISECTION_STEPS


# The robust start, in its order: the plain SDP (unless the target is below 1 or the stage needs a rate program
# anyway), then the retries, until gains verify and their Q certifies λ ≤ the target (synthesis/robust_start.py).
ROBUST_START: tuple[Program, ...] = (
    Program.BLOCK_DIAGONAL,
    Program.RATE_RETRY,
    Program.CONTINUATION,
    Program.MARGIN_RETRY,
    Program.SCS_RETRY,
)


def _robust_start(stage: Stage, target: float, accept_plain: bool, after: str) -> list[Rung]:
    """The rungs of the robust start toward ``target`` (1, or options.rate) in ``stage``."""
    rungs, condition = [], after
    settings = MappingProxyType({"target": target})
    if target >= 1 and accept_plain:
        what = "the block-diagonal SDP (λ = 1, unscaled); its verified gains are accepted"
        action = "robust_start.plain_sdp"
        rungs.append(
            Rung(Program.BLOCK_DIAGONAL, "block_diagonal", after + what, stage, action, nothing_kept, (), settings)
        )
        condition = "if it gave no verified gains and was not infeasible: "
    at = f"λ = {target:g}·(1 − 10⁻³)"
    for program, action, what in (
        (Program.RATE_RETRY, "robust_start.rate_retry", f"the rate program scaled by ρ(A) at {at}"),
        (
            Program.CONTINUATION,
            "robust_start.continuation",
            f"continuation from λ = 1.1·max(1, ρ(A)) down to {at}, rescaled at each step",
        ),
        (
            Program.MARGIN_RETRY,
            "robust_start.margin_retry",
            "the same λ with a 100× smaller margin, in the best coordinates found",
        ),
        (Program.SCS_RETRY, "robust_start.scs_retry", "SCS instead of Clarabel, its answer verified like any other"),
    ):
        rungs.append(Rung(program, "block_diagonal", condition + what, stage, action, start_open, (), settings))
        condition = "if still no verified point certifying the target: "
    return rungs


def _required_rate_descent(problem: Problem, stage: Stage) -> list[Rung]:
    """A required rate below 1 (lossless) that the robust start did not certify gets fastest's rate descent, which
    certifies rates the feasibility program fails on (rate.py), stopping once the rate is certified."""
    rate = problem.options.rate
    if rate is None or rate >= 1 or problem.loses_messages:
        return []
    tolerance, steps = bisection_bracket(problem.stacked_states)
    return [
        Rung(
            Program.RATE_DESCENT,
            "block_diagonal",
            "if still no verified point certifying the target: objective 'fastest''s rate descent, the margin program"
            f" from the best certified λ down, halving, at most {steps} solves, stopping once λ ≤ {rate:g} is"
            " certified; its verified design of the least certified λ ≤ options.rate starts the design",
            stage,
            "robust_start.required_rate_descent",
            nothing_kept,
            settings=MappingProxyType({"tolerance": tolerance, "steps": steps, "target": rate}),
        )
    ]


_AFTER = {
    Stage.FACTOR_WIDTH: "if the factor-width certificate gave no verified gains: ",
    Stage.BLUE: "if the fixed point gave no verified gains: ",
}


def _after(previous: Stage | None) -> str:
    """How a stage's first rungs say that they run only when the stage before gave nothing."""
    return _AFTER.get(previous, "")


def _blue(problem: Problem, limits: DesignLimits, previous: Stage | None) -> list[Rung]:
    noise = "the problem's noise" if problem.noise is not None else "unit noise (Σ_w = I, Σ_i = I)"
    why = (
        f"N·n_x ≥ {BLUE_FROM}"
        if problem.options.objective == "min_variance"
        else f"N·n_x ≥ {FACTOR_WIDTH_FROM} with n_x ≥ {BLUE_STATES_FROM}"
    )
    return [
        Rung(
            Program.BLUE_START,
            "full",
            "the fixed point of the best linear unbiased combination at each node (a steady-state distributed"
            f" Kalman filter's covariance recursion, with {noise}; no SDP), at most {BLUE_ITERATIONS} steps; its"
            f" gains kept if they pass the independent verification, with its Stein solution as Q ({why})",
            Stage.BLUE,
            "blue_start.fixed_point_start",
            settings=MappingProxyType({"iterations": BLUE_ITERATIONS}),
        )
    ]


def _factor_width(problem: Problem, limits: DesignLimits, previous: Stage | None) -> list[Rung]:
    rungs = _factor_width_rungs(problem, limits)
    if previous is None:
        return rungs
    first, *rest = rungs  # the first says when the stage runs; the others' reasons say their own conditions
    return [replace(first, reason=_after(previous) + first.reason, when=nothing_kept)] + [
        replace(rung, when=nothing_kept) for rung in rest
    ]


def _factor_width_rungs(problem: Problem, limits: DesignLimits) -> list[Rung]:
    objective, stacked = problem.options.objective, problem.stacked_states
    if problem.options.lyapunov == "factor_width":
        why = "options.lyapunov 'factor_width'"
    elif stacked > limits.max_block_diagonal_stacked_states:
        why = f"N·n_x = {stacked} > {limits.max_block_diagonal_stacked_states}: no other certificate is affordable"
    else:
        why = f"N·n_x ≥ {FACTOR_WIDTH_FROM}: a fraction of the block-diagonal SDP's cost, so tried first"
    if objective == "fastest":
        bracket = MappingProxyType({"tolerance": FACTOR_WIDTH_TOLERANCE, "solves": FACTOR_WIDTH_SOLVES})
        return [
            Rung(
                Program.FACTOR_WIDTH,
                "factor_width",
                f"bisection on λ in (0, 1] with the block factor-width-two SDP, one row per solve ({why})",
                Stage.FACTOR_WIDTH,
                "scalable.factor_width_bisection",
                settings=bracket,
            )
        ]
    if objective == "min_variance":
        return [
            Rung(
                Program.FACTOR_WIDTH_MIN_VARIANCE,
                "factor_width",
                f"the block factor-width-two min-variance SDP ({why})",
                Stage.FACTOR_WIDTH,
                "scalable.factor_width_min_variance",
            ),
            Rung(
                Program.FACTOR_WIDTH,
                "factor_width",
                "if the min-variance program gave no verified gains: the feasibility SDP, so a verified"
                " design is still returned",
                Stage.FACTOR_WIDTH,
                "scalable.factor_width_fallback",
                nothing_kept,
            ),
        ]
    rate = problem.options.rate
    at = f" at rate {rate:g}" if rate is not None else ""
    return [
        Rung(
            Program.FACTOR_WIDTH,
            "factor_width",
            f"the block factor-width-two SDP{at} ({why})",
            Stage.FACTOR_WIDTH,
            "scalable.factor_width_sdp",
        )
    ]


def _feasible(problem: Problem, limits: DesignLimits, previous: Stage | None) -> list[Rung]:
    rungs = _robust_start(Stage.FEASIBLE, problem.options.rate or 1.0, True, _after(previous))
    rungs += _required_rate_descent(problem, Stage.FEASIBLE) + _lossless_default(problem, Stage.FEASIBLE)
    return rungs + _markov_program(problem)


# The mode-coupled program of bursty loss (synthesis/markov_program.py) is built up to this many bursty edges (2^K
# mode LMIs, every one coupled to every full P_m) and 2^K·side² entries of those LMIs. Measured (one solve, 2
# cores): 8 modes of side 12 in 0.5 s, 16 of side 16 in 6 s, 32 of side 16 in 25 s, 64 of side 20 in 490 s.
MARKOV_MAX_MODE_EDGES = 5
MARKOV_MAX_ENTRIES = 10_000


def markov_lmi_side(problem: Problem) -> int:
    """The side of one mode LMI of the mode-coupled program: 2·N·n_x, and n_x per memoryless lossy edge."""
    chains = problem.link_chains
    return 2 * problem.stacked_states + int((chains.lossy & ~chains.bursty).sum()) * problem.n_states


def markov_size_refusal(problem: Problem) -> str | None:
    """Why the mode-coupled program is not built for this bursty loss (its size), else None."""
    bursty, side = int(problem.link_chains.bursty.sum()), markov_lmi_side(problem)
    if bursty <= MARKOV_MAX_MODE_EDGES and 2**bursty * side**2 <= MARKOV_MAX_ENTRIES:
        return None
    return (
        f"options.link_loss has {bursty} edges with bursty loss: the mode-coupled LMI needs 2^{bursty} LMIs of side"
        f" {side}, and it is built up to {MARKOV_MAX_MODE_EDGES} bursty edges and 2^K·side² = {MARKOV_MAX_ENTRIES}"
        " entries"
    )


def _markov_program(problem: Problem) -> list[Rung]:
    """Bursty loss: the mode-coupled program where the programs for independent loss gave no gains that the exact
    Markov test accepts."""
    if not problem.bursty_loss:
        return []
    modes = 2 ** int(problem.link_chains.bursty.sum())
    return [
        Rung(
            Program.MARKOV_PROGRAM,
            "full",
            "if no gains so far are mean-square stable under the bursty loss: the mode-coupled LMI of the Markov"
            f" jump error system ({modes} loss modes, one full P_m each, coupled by the chains' transitions; the"
            " gains in a block-diagonal slack Q shared by the modes), its gains accepted only if the exact Markov"
            " test proves them mean-square stable",
            Stage.FEASIBLE,
            "robust_start.markov_program",
            nothing_kept,
            skipped=markov_size_refusal(problem),
        )
    ]


def _lossless_default(problem: Problem, stage: Stage) -> list[Rung]:
    """With lost messages and no required rate, the default design (the block-diagonal SDP without loss) is a
    candidate: designing for a loss can lower the loss margin for little gain (docs/guide/lost-messages.md)."""
    if not problem.loses_messages or problem.options.rate is not None:
        return []
    figure = "the larger loss margin (stable on all of [0, p])"
    if stage is Stage.MIN_VARIANCE:
        figure = "the lower exact lossy MSE"
    return [
        Rung(
            Program.LOSSLESS_DEFAULT,
            "block_diagonal",
            "the default design's block-diagonal SDP without loss (λ = 1), its gains a candidate if mean-square stable"
            f" at options.link_loss: of it and the lossy design, {figure} is kept, and the result says what each"
            " gives",
            stage,
            "robust_start.lossless_default",
        )
    ]


def _fastest(problem: Problem, limits: DesignLimits, previous: Stage | None) -> list[Rung]:
    stacked, lossless = problem.stacked_states, not problem.loses_messages
    tolerance, steps = bisection_bracket(stacked)
    bracket = MappingProxyType({"tolerance": tolerance, "steps": steps})
    rungs = []
    if stacked < COARSE_FROM and problem.options.rate is None:
        rungs.append(
            Rung(
                Program.BLOCK_DIAGONAL,
                "block_diagonal",
                _after(previous) + "the block-diagonal SDP (λ = 1, unscaled), the default design's first rung: its"
                f" verified gains are returned if nothing faster verifies (N·n_x < {COARSE_FROM})",
                Stage.FASTEST,
                "fastest.default_design",
            )
        )
    if lossless:
        rungs.append(
            Rung(
                Program.RATE_DESCENT,
                "block_diagonal",
                _after(previous) + "the margin program at λ = 1, then at half the best certified λ, down to the rate"
                f" floor: at most {steps} solves, a step that certifies nothing better halved (in log λ) until it"
                f" is within {tolerance:g}; of the verified steps, the least ρ(S) is kept",
                Stage.FASTEST,
                "fastest.rate_descent",
                settings=bracket,
            )
        )
    fallback = "if the rate descent certified nothing: " if lossless else _after(previous)
    rungs += _robust_start(Stage.FASTEST, 1.0, False, fallback)
    rungs += [
        Rung(
            Program.BISECTION,
            "block_diagonal",
            f"{'if the rate descent certified nothing, after the robust start: ' if lossless else ''}"
            "bisection on the certified λ down to the rate floor, to a"
            f" {tolerance:g} relative bracket in at most {steps} steps",
            Stage.FASTEST,
            "fastest.bisection",
            started,
            (Program.BISECTION_RETRY,),
            bracket,
        ),
        Rung(
            Program.BISECTION_RETRY,
            "block_diagonal",
            "if a bisection step fails numerically: the same λ once more in the best Q's coordinates",
            Stage.FASTEST,
            None,  # run and recorded by the bisection
            _run_by_an_earlier_rung,
        ),
    ]
    if stacked <= POLISH_MAX_STACKED and lossless:  # the polish lowers ρ(S), not the lossy ρ(T_p)
        rungs.append(
            Rung(
                Program.POLISH,
                "full",
                f"BFGS on ρ(S) (N·n_x ≤ {POLISH_MAX_STACKED}), kept only if verified and better in ρ(S) and λ",
                Stage.FASTEST,
                "fastest.polish_kept",
                kept,
            )
        )
    return rungs


def _min_variance(problem: Problem, limits: DesignLimits, previous: Stage | None) -> list[Rung]:
    lossless, stacked = not problem.loses_messages, problem.stacked_states
    rungs = [] if previous is Stage.FACTOR_WIDTH else _min_variance_sdps(problem, previous)
    if problem.bursty_loss:
        return rungs + _markov_descent(problem)
    if not lossless or stacked > DESCENT_MAX_STACKED:
        return rungs  # the descent lowers the MSE without loss, not the lossy MSE options.link_loss asks for
    rate = problem.options.rate
    keeps = (
        f"ρ(S) < {rate:g}, certified"
        if rate is not None
        else (
            f"ρ(S) < max({DESCENT_RADII[0]:g}, its start's), again under {DESCENT_RADII[1]:g} if those gains fail the"
            " verification"
        )
    )
    evaluations = descent_evaluations(stacked)
    what = (
        f"BFGS (L-BFGS where the gains are too many for a dense estimate) on the exact MSE over the structured gains"
        f" from the kept design ({keeps}): a Wolfe line search keeps every iterate inside and its Stein"
        " certificate resolved in floating point; it stops at"
        f" a relative gradient norm ≤ {DESCENT_TOLERANCE:g} or after {DESCENT_ITERATIONS} iterations /"
        f" {evaluations} evaluations (two Stein solves each); kept if the gains verify and lower the exact"
        + (
            " MSE and a full Q certifies the rate"
            if rate is not None
            else " MSE, certified by a full Q if one is found, else by the verification's Stein solution"
        )
    )
    return [*rungs, _descent_rung(what, "min_variance.mse_descent", evaluations)]


def _descent_rung(what: str, action: str, evaluations: int, sizes: Mapping[str, int] | None = None) -> Rung:
    """The rung of a descent on the exact MSE from the kept design, with the descent's budget (and ``sizes`` for
    its footprint)."""
    budget = MappingProxyType(
        {"iterations": DESCENT_ITERATIONS, "evaluations": evaluations, "tolerance": DESCENT_TOLERANCE, **(sizes or {})}
    )
    return Rung(Program.MIN_VARIANCE_DESCENT, "full", what, Stage.MIN_VARIANCE, action, kept, settings=budget)


def _markov_descent(problem: Problem) -> list[Rung]:
    """Bursty loss: the descent on the exact MSE of the Markov jump error system from the kept design, up to
    :data:`MARKOV_DESCENT_UNKNOWNS` (beyond, the lossy SDPs' design is the answer)."""
    bursty, stacked = int(problem.link_chains.bursty.sum()), problem.stacked_states
    unknowns = 2**bursty * stacked * (stacked + 1) // 2
    if unknowns > MARKOV_DESCENT_UNKNOWNS:
        return []
    evaluations = int(min(DESCENT_EVALUATIONS, max(10, MARKOV_DESCENT_WORK / unknowns**2)))
    what = (
        "BFGS on the exact MSE of the Markov jump error system (the bursty loss's modes) over the structured gains"
        f" from the kept design, with ρ(S) < max({DESCENT_RADIUS:g}, its start's) and S's Stein certificate resolved"
        " in floating point; a Wolfe line search keeps ρ of the Markov second-moment map below 1 (the MSE is"
        f" infinite beyond); it stops at a relative gradient norm ≤ {DESCENT_TOLERANCE:g}, after"
        f" {DESCENT_ITERATIONS} iterations / {evaluations} evaluations (the map on its {unknowns} unknowns formed"
        " and factorised once each) or where no step lowers the MSE; kept if the gains verify, are mean-square"
        " stable by the exact Markov test and lower its exact MSE"
    )
    modes = {"markov_unknowns": unknowns, "markov_tuple_floats": 2**bursty * stacked**2}  # its footprint's sizes
    return [_descent_rung(what, "min_variance.markov_descent", evaluations, modes)]


def _min_variance_sdps(problem: Problem, previous: Stage | None) -> list[Rung]:
    """The robust start and the min-variance SDPs; after the fixed point, only if its gains did not verify."""
    lossless, after_blue = not problem.loses_messages, previous is Stage.BLUE
    rungs = _robust_start(Stage.MIN_VARIANCE, problem.options.rate or 1.0, True, _after(previous))
    rungs += _required_rate_descent(problem, Stage.MIN_VARIANCE)
    # the SDP that a full descent follows stops early (its start is a candidate anyway); else the solver's default
    iterations = MIN_VARIANCE_ITERATIONS if lossless and problem.stacked_states <= COARSE_FROM else None
    reason = "the min-variance SDP (the robust start's design stays a candidate; the lower exact MSE is kept)"
    action = "min_variance.min_variance_sdp"
    rungs += [
        Rung(
            Program.MIN_VARIANCE,
            "block_diagonal",
            ("if the robust start ran: " if after_blue else "") + reason,
            Stage.MIN_VARIANCE,
            action,
            started if after_blue else kept,
            settings=MappingProxyType({"solver": "CLARABEL", "rescaled": False, "max_iterations": iterations}),
        ),
        Rung(
            Program.MIN_VARIANCE_RESCALED,
            "block_diagonal",
            "if it gave no verified design: the same, rescaled by the start's Q",
            Stage.MIN_VARIANCE,
            action,
            started_without_min_variance_design if after_blue else no_min_variance_design,
            settings=MappingProxyType({"solver": "CLARABEL", "rescaled": True, "max_iterations": iterations}),
        ),
    ]
    if lossless:
        return rungs
    scs = MappingProxyType({"solver": "SCS", "rescaled": False, "max_iterations": None})
    return [
        *rungs,
        Rung(
            Program.MIN_VARIANCE_SCS,
            "block_diagonal",
            "if still none: the same with SCS"
            + ("" if problem.bursty_loss else " (lost messages: no descent on the exact MSE)"),
            Stage.MIN_VARIANCE,
            action,
            no_min_variance_design,
            settings=scs,
        ),
        *_lossless_default(problem, Stage.MIN_VARIANCE),
    ]


def _algorithm_1(problem: Problem, limits: DesignLimits, previous: Stage | None) -> list[Rung]:
    rungs: list[Rung] = []
    lmi = "the starting LMI (iter_LMI) of Algorithm 1, as in the paper"
    if problem.options.start == "block_diagonal":
        rungs = _robust_start(Stage.ALGORITHM_1, 1.0, True, _after(previous))
        rungs[0] = replace(rungs[0], reason=rungs[0].reason + " as the complementary start P_0 = Q_0⁻¹")
        lmi = "if the block-diagonal start gave no verified point: " + lmi
    rungs += [
        Rung(Program.LMI_START, "full", lmi, Stage.ALGORITHM_1, "algorithm.lmi_start", nothing_kept),
        Rung(
            Program.CCL,
            "full",
            "while ‖Q_k P_k − I‖ > options.tolerance (at most options.max_iterations): the CCL step 𝒫_k,"
            " stopping early once the NMI holds",
            Stage.ALGORITHM_1,
            "algorithm.ccl",
        ),
    ]
    return rungs


_STAGE_RUNGS = {
    Stage.BLUE: _blue,
    Stage.FACTOR_WIDTH: _factor_width,
    Stage.FEASIBLE: _feasible,
    Stage.FASTEST: _fastest,
    Stage.MIN_VARIANCE: _min_variance,
    Stage.ALGORITHM_1: _algorithm_1,
}


def refusals(problem: Problem, limits: DesignLimits | None = None) -> list[FieldError]:
    """What stops :func:`dse_engine.design` from running these options on this problem (other commands ignore them)."""
    limits = limits or DesignLimits()
    options, stacked = problem.options, problem.stacked_states
    errors = []
    if options.lyapunov == "full" and stacked > limits.max_full_stacked_states:
        errors.append(
            FieldError(
                "options.lyapunov",
                f"N·n_x = {stacked} is above {limits.max_full_stacked_states}, the largest size"
                " a full-Q design (Algorithm 1) finishes in reasonable time; use options.lyapunov"
                " 'auto' (the default) or 'block_diagonal', which scale further",
            )
        )
    if options.lyapunov == "full" and (options.objective != "feasible" or options.rate is not None):
        errors.append(
            FieldError(
                "options.lyapunov",
                "options.objective 'fastest' and 'min_variance' and options.rate are designed with the"
                " block-diagonal programs; use options.lyapunov 'auto' or 'block_diagonal'",
            )
        )
    block_diagonal_limit = limits.max_block_diagonal_stacked_states
    if options.lyapunov == "block_diagonal" and stacked > block_diagonal_limit:
        errors.append(
            FieldError(
                "options.lyapunov",
                f"N·n_x = {stacked} is above {block_diagonal_limit}, the largest size the full block-diagonal"
                " SDP solves in reasonable time and memory; use options.lyapunov 'auto' (the default) or"
                " 'factor_width', which take larger networks",
            )
        )
    errors += _lossy_refusals(problem, limits)
    errors += _unused_option_refusals(problem, limits)
    if options.objective == "min_variance" and problem.noise is None:
        errors.append(
            FieldError(
                "options.noise",
                "options.objective 'min_variance' needs options.noise: the process and measurement"
                " noise covariances whose steady-state error variance it minimises",
            )
        )
    if not errors:
        errors += _budget_refusals(problem, limits)
    return errors


# Options that only Algorithm 1 (the full-Q iteration) reads, with what they set.
ALGORITHM_1_OPTIONS = {
    "start": "how Algorithm 1 starts",
    "tolerance": "when Algorithm 1's CCL iteration stops (‖Q_k P_k − I‖ below it)",
    "max_iterations": "how many CCL iterations Algorithm 1 runs at most",
}


def _unused_option_refusals(problem: Problem, limits: DesignLimits) -> list[FieldError]:
    """An option of Algorithm 1 set (to other than its default) where the plan does not run Algorithm 1: it could
    never be used, so it is refused rather than ignored."""
    options = problem.options
    changed = [
        name for name in ALGORITHM_1_OPTIONS if getattr(options, name) != DesignOptions.model_fields[name].default
    ]
    if not changed or Stage.ALGORITHM_1 in _stages(problem, limits):
        return []
    why = _no_algorithm_1(problem, limits)
    return [
        FieldError(
            f"options.{name}",
            f"options.{name} sets {ALGORITHM_1_OPTIONS[name]}, and this design does not run Algorithm 1 ({why}):"
            " it runs for objective 'feasible' without options.rate or options.link_loss, with options.lyapunov"
            f" 'full', or 'auto' up to N·n_x = {limits.max_full_stacked_states}; leave options.{name} out, or ask"
            " for such a design",
        )
        for name in changed
    ]


def _no_algorithm_1(problem: Problem, limits: DesignLimits) -> str:
    """Why the plan of these options has no Algorithm 1, in the user's terms."""
    options = problem.options
    if problem.loses_messages:
        return "options.link_loss is designed with the block-diagonal programs"
    if options.objective != "feasible":
        return f"objective '{options.objective}' is designed with the block-diagonal programs"
    if options.rate is not None:
        return "options.rate is designed with the block-diagonal programs"
    if options.lyapunov in ("block_diagonal", "factor_width"):
        return f"options.lyapunov '{options.lyapunov}'"
    return f"N·n_x = {problem.stacked_states} is above {limits.max_full_stacked_states}"


def _budget_refusals(problem: Problem, limits: DesignLimits) -> list[FieldError]:
    """Every rung that can find gains is above the memory budget: nothing the design would run can answer."""
    sources = [rung for rung in _rungs(problem, limits) if rung.finds_gains]
    if not sources or any(rung.skipped is None for rung in sources):
        return []
    least = min(sources, key=lambda rung: rung.footprint.memory_mb)
    return [
        FieldError(
            "options",
            f"no program that can find gains fits the design's memory budget: the least, {least.program.value}, is"
            f" {least.skipped}; raise the budget (DesignLimits.memory_budget_mb), or design a smaller network"
            + (
                ", or use options.lyapunov 'factor_width', whose SDP grows linearly with the network"
                if problem.options.lyapunov != "factor_width" and not problem.loses_messages
                else ""
            ),
        )
    ]


def _lossy_refusals(problem: Problem, limits: DesignLimits) -> list[FieldError]:
    """options.link_loss is designed by the full block-diagonal programs only."""
    options, stacked = problem.options, problem.stacked_states
    if not problem.loses_messages:
        return []
    if options.lyapunov in ("full", "factor_width"):
        return [
            FieldError(
                "options.link_loss",
                f"options.link_loss is designed with the block-diagonal programs, not options.lyapunov"
                f" '{options.lyapunov}'; use options.lyapunov 'auto' or 'block_diagonal'",
            )
        ]
    if stacked > limits.max_block_diagonal_stacked_states:
        return [
            FieldError(
                "options.link_loss",
                f"N·n_x = {stacked} is above {limits.max_block_diagonal_stacked_states}, the largest size the"
                " block-diagonal SDP, the only program with a lossy variant, solves in reasonable time and memory",
            )
        ]
    refusal = loss_floor_refusal(problem)
    return ([] if refusal is None else [refusal]) + _bursty_refusals(problem)


def _bursty_refusals(problem: Problem) -> list[FieldError]:
    """Bursty options.link_loss: the lossy programs design for independent loss at each edge's mean loss, and the
    exact Markov test accepts or refuses the gains; min_variance then descends on the exact Markov MSE. A rate or
    objective fastest would need a certificate of the Markov jump system, which no program gives, so only
    objectives feasible and min_variance without a rate, and only up to the Markov analysis's size, are answered."""
    if not problem.bursty_loss:
        return []
    from dse_engine.checks.markov_loss import MAX_MODE_EDGES, MAX_MODE_ENTRIES  # numpy: only for bursty loss

    options, errors = problem.options, []
    if options.objective == "fastest" or options.rate is not None:
        field = "options.objective" if options.objective == "fastest" else "options.rate"
        errors.append(
            FieldError(
                field,
                f"{field} is not designed for a bursty (gilbert_elliott) options.link_loss: its programs certify"
                " independent loss; use objective 'feasible' or 'min_variance' without options.rate, whose gains are"
                " accepted only if the exact Markov test proves them mean-square stable under the bursty loss",
            )
        )
    bursty, stacked = int(problem.link_chains.bursty.sum()), problem.stacked_states
    if bursty > MAX_MODE_EDGES or 2**bursty * stacked**2 > MAX_MODE_ENTRIES:
        errors.append(
            FieldError(
                "options.link_loss",
                f"{bursty} edges with bursty loss at N·n_x = {stacked} need 2^{bursty} loss modes of"
                f" {stacked}² numbers, beyond the exact Markov test (up to {MAX_MODE_EDGES} bursty edges and"
                f" {MAX_MODE_ENTRIES:.3g} numbers), so no design could be verified; give fewer edges a"
                " gilbert_elliott loss",
            )
        )
    return errors


def loss_floor_refusal(problem: Problem) -> FieldError | None:
    """options.link_loss at or above the loss floor: no gains are mean-square stable there (a proof, not a
    conservative test: dse_engine.checks.loss), so no program is run; a study's candidate is answered with it."""
    from dse_engine.checks.loss import floor_crossing, loss_floor  # numpy: only for a problem that loses messages

    crossing = floor_crossing(problem) if problem.loses_messages else None
    if crossing is None:
        return None
    messages = "its in-message" if crossing.degree == 1 else f"all {crossing.degree} of its in-messages"
    losing = (
        f"keeps losing {messages}, once lost, in the next step with probability {crossing.all_lost:.6g}"
        if problem.bursty_loss
        else f"loses {messages} in a step with probability {crossing.all_lost:.6g}"
    )
    return FieldError(
        "options.link_loss",
        f"no gains of this observer are mean-square stable at this loss: node '{crossing.node}' {losing},"
        " and then runs open loop on the mode"
        f" |λ| = {abs(crossing.mode):.6g} that it cannot see alone, so its mean-square error grows by at least"
        f" {crossing.all_lost:.6g}·|λ|² = {crossing.growth:.6g} ≥ 1 per step, whatever the gains. The loss floor"
        f" of this plant and graph is {loss_floor(problem):.6g}: a uniform loss must be below it"
        " (performance.loss_floor, dse_engine.checks.loss). Design for a lower loss, or let that node see the"
        " mode itself (a sensor) or receive from more neighbours (an edge)",
    )


def run_limits(options: DesignOptions, default: DesignLimits, accepted: DesignLimits) -> DesignLimits:
    """The limits a stored design runs under (the service's policy). An explicit choice (``lyapunov`` full or
    block_diagonal) was accepted at submission under the limits then in force, so it runs whatever its size
    (the ``accepted`` limits); ``auto`` keeps the ``default`` thresholds for which rung is affordable."""
    if options.lyapunov == "full":
        return replace(default, max_full_stacked_states=accepted.max_full_stacked_states)
    if options.lyapunov == "block_diagonal":
        return replace(default, max_block_diagonal_stacked_states=accepted.max_block_diagonal_stacked_states)
    return default
