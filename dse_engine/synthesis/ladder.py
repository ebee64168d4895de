"""The design ladder: which programs :func:`dse_engine.design` runs, in which order, and why.

:func:`plan` is pure (numpy-free arithmetic on the problem's sizes and options; no SDP is built
or solved). :func:`dse_engine.design` asks it for the plan and runs its stages in order, so the
plan and the execution cannot disagree. Every routing rule and size threshold lives here:

- ``lyapunov: factor_width``, and ``auto`` above ``limits.max_block_diagonal_stacked_states``: only the
  block factor-width-two certificate (:mod:`dse_engine.synthesis.scalable`); its answer is final.
- ``auto`` with objective ``feasible`` from N·n_x = :data:`FACTOR_WIDTH_FROM` on: the factor-width
  certificate first (it costs a fraction of the block-diagonal SDP), the block-diagonal programs if
  it gives no verified gains.
- ``fastest`` and ``min_variance`` (and a required ``rate``): the block-diagonal programs of
  :mod:`dse_engine.synthesis.objectives` (``fastest``: the rate descent on the margin program; with lost
  messages, or where the descent certifies nothing, the robust start and the bisection).
- ``feasible`` otherwise: Algorithm 1 (full Q) where it is affordable (N·n_x ≤
  ``limits.max_full_stacked_states``), the block-diagonal design where not, or when asked for.

- with lost messages (options.link_loss, some p > 0): the lossy block-diagonal programs of every objective
  (full cone; no factor-width certificate, no Algorithm 1, no ρ(S) polish), each rung's reason saying so.

A rung whose ``reason`` starts with "if" runs only when the rungs before it gave no answer.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any, Literal

from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.limits import SizeLimits
from dse_engine.model.options import DesignOptions
from dse_engine.model.problem import Problem

FACTOR_WIDTH_FROM = 100  # N·n_x from which auto tries the factor-width certificate first (feasible)
COARSE_FROM = 100  # N·n_x from which one SDP takes tens of seconds (80 s on the 10×10 ring): at most 4 steps
POLISH_MAX_STACKED = 100  # N·n_x up to which the ρ(S) polish runs (it needs eigenvectors of S per step)
DESCENT_MAX_STACKED = 100  # N·n_x up to which min_variance descends the exact MSE (two Stein solves per step)
DESCENT_RADIUS = 0.99  # ρ(S) the descent may reach unless its start is above (variance_descent.descend)
BISECTION_TOLERANCE = 0.02  # relative width of the final bracket on λ
LARGE_TOLERANCE = 0.1  # the same from COARSE_FROM on
BISECTION_STEPS = 8
LARGE_STEPS = 4
FACTOR_WIDTH_TOLERANCE = 0.05  # the factor-width bisection's relative bracket: every step is one large SDP
FACTOR_WIDTH_SOLVES = 12  # its most solves, λ = 1 included


@dataclass(frozen=True)
class DesignLimits(SizeLimits):
    """Where each program stops being affordable: the routing thresholds of :func:`plan` and :func:`refusals`
    (a problem's own size limits are :class:`~dse_engine.model.limits.ProblemLimits`); the service sets its own."""

    # Largest N·n_x for the full block-diagonal SDP (5–8 min and 1.2–2.5 GB at 400; out of memory at 1000).
    max_block_diagonal_stacked_states: int = 400
    # Largest N·n_x for lyapunov = "full": one CCL iteration there takes about 30 s and
    # 1.9 GB on 2 cores, and the cost grows like (N·n_x)^6 (benchmarks/design_benchmark.py).
    max_full_stacked_states: int = 40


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


class Stage(StrEnum):
    """A run of rungs that one function of the engine executes; :func:`dse_engine.design` runs them in order."""

    FACTOR_WIDTH = "factor_width"  # dse_engine.synthesis.scalable.design_scalable
    FEASIBLE = "feasible"  # dse_engine.synthesis.objectives.design_feasible
    FASTEST = "fastest"  # dse_engine.synthesis.objectives.design_fastest
    MIN_VARIANCE = "min_variance"  # dse_engine.synthesis.objectives.design_min_variance
    ALGORITHM_1 = "algorithm_1"  # dse_engine.synthesis.algorithm (full Q)


Certificate = Literal["block_diagonal", "factor_width", "full"]


@dataclass(frozen=True)
class Rung:
    """One program of the plan: its history-row name, the certificate its answer carries, why it is there."""

    program: Program
    certificate: Certificate
    reason: str
    stage: Stage

    def to_dict(self) -> dict[str, str]:
        return {
            "program": self.program.value,
            "certificate": self.certificate,
            "reason": self.reason,
            "stage": self.stage.value,
        }


@dataclass(frozen=True)
class Plan:
    """The ordered rungs :func:`dse_engine.design` will try on a problem."""

    rungs: tuple[Rung, ...]
    stacked_states: int  # N·n_x
    objective: str
    lyapunov: str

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

    def to_dict(self) -> dict[str, Any]:
        return {
            "stacked_states": self.stacked_states,
            "objective": self.objective,
            "lyapunov": self.lyapunov,
            "rungs": [rung.to_dict() for rung in self.rungs],
        }

    def to_text(self) -> str:
        lines = [f"N·n_x = {self.stacked_states}, objective {self.objective}, lyapunov {self.lyapunov}:"]
        width = max(len(rung.program.value) for rung in self.rungs)
        for k, rung in enumerate(self.rungs, 1):
            lines.append(f"{k:>3}. {rung.program.value:<{width}}  [{rung.certificate}]  {rung.reason}")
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
    rungs: list[Rung] = []
    for stage in _stages(problem, limits):
        rungs.extend(_STAGE_RUNGS[stage](problem, limits, bool(rungs)))
    if problem.loses_messages:
        rungs = [replace(rung, reason=rung.reason + LOSSY_REASON) for rung in rungs]
    return Plan(tuple(rungs), problem.stacked_states, problem.options.objective, problem.options.lyapunov)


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
        if stacked > limits.max_block_diagonal_stacked_states:
            return (Stage.FACTOR_WIDTH,)  # no other program is affordable
        # fastest and min_variance run on the less conservative block-diagonal programs wherever those are affordable.
        if options.objective == "feasible" and stacked >= FACTOR_WIDTH_FROM:
            first = (Stage.FACTOR_WIDTH,)
    if options.objective == "fastest":
        return (*first, Stage.FASTEST)
    if options.objective == "min_variance":
        return (*first, Stage.MIN_VARIANCE)
    affordable = stacked <= limits.max_full_stacked_states
    if options.rate is not None or options.lyapunov == "block_diagonal" or not affordable:
        return (*first, Stage.FEASIBLE)
    return (*first, Stage.ALGORITHM_1)


def bisection_bracket(stacked_states: int) -> tuple[float, int]:
    """The relative tolerance and the most steps of the fastest block-diagonal design's rate search (the rate
    descent, or the bisection).

    Clarabel has no warm start and a solve costs the same at every λ (about 80 s at N·n_x = 400), so
    large problems get a coarser bracket.
    """
    if stacked_states >= COARSE_FROM:
        return LARGE_TOLERANCE, LARGE_STEPS
    return BISECTION_TOLERANCE, BISECTION_STEPS


def _robust_start(stage: Stage, target: float, accept_plain: bool, after: str) -> list[Rung]:
    """The rungs of :func:`dse_engine.synthesis.objectives.robust_start`, in its order."""
    rungs, condition = [], after
    if target >= 1 and accept_plain:
        what = "the block-diagonal SDP (λ = 1, unscaled); its verified gains are accepted"
        rungs.append(Rung(Program.BLOCK_DIAGONAL, "block_diagonal", after + what, stage))
        condition = "if it gave no verified gains and was not infeasible: "
    at = f"λ = {target:g}·(1 − 10⁻³)"
    for program, what in (
        (Program.RATE_RETRY, f"the rate program scaled by ρ(A) at {at}"),
        (Program.CONTINUATION, f"continuation from λ = 1.1·max(1, ρ(A)) down to {at}, rescaled at each step"),
        (Program.MARGIN_RETRY, "the same λ with a 100× smaller margin, in the best coordinates found"),
        (Program.SCS_RETRY, "SCS instead of Clarabel, its answer verified like any other"),
    ):
        rungs.append(Rung(program, "block_diagonal", condition + what, stage))
        condition = "if still no verified point certifying the target: "
    return rungs


def _after(previous: bool) -> str:
    return "if the factor-width certificate gave no verified gains: " if previous else ""


def _factor_width(problem: Problem, limits: DesignLimits, previous: bool) -> list[Rung]:
    objective, stacked = problem.options.objective, problem.stacked_states
    if problem.options.lyapunov == "factor_width":
        why = "options.lyapunov 'factor_width'"
    elif stacked > limits.max_block_diagonal_stacked_states:
        why = f"N·n_x = {stacked} > {limits.max_block_diagonal_stacked_states}: no other certificate is affordable"
    else:
        why = f"N·n_x ≥ {FACTOR_WIDTH_FROM}: a fraction of the block-diagonal SDP's cost, so tried first"
    if objective == "fastest":
        return [
            Rung(
                Program.FACTOR_WIDTH,
                "factor_width",
                f"bisection on λ in (0, 1] with the block factor-width-two SDP, one row per solve ({why})",
                Stage.FACTOR_WIDTH,
            )
        ]
    if objective == "min_variance":
        return [
            Rung(
                Program.FACTOR_WIDTH_MIN_VARIANCE,
                "factor_width",
                f"the block factor-width-two min-variance SDP ({why})",
                Stage.FACTOR_WIDTH,
            ),
            Rung(
                Program.FACTOR_WIDTH,
                "factor_width",
                "if the min-variance program gave no verified gains: the feasibility SDP, so a verified"
                " design is still returned",
                Stage.FACTOR_WIDTH,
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
        )
    ]


def _feasible(problem: Problem, limits: DesignLimits, previous: bool) -> list[Rung]:
    return _robust_start(Stage.FEASIBLE, problem.options.rate or 1.0, True, _after(previous))


def _fastest(problem: Problem, limits: DesignLimits, previous: bool) -> list[Rung]:
    stacked = problem.stacked_states
    tolerance, steps = bisection_bracket(stacked)
    rungs = []
    if stacked < COARSE_FROM and problem.options.rate is None:
        rungs.append(
            Rung(
                Program.BLOCK_DIAGONAL,
                "block_diagonal",
                _after(previous) + "the block-diagonal SDP (λ = 1, unscaled), the default design's first rung: its"
                f" verified gains are returned if nothing faster verifies (N·n_x < {COARSE_FROM})",
                Stage.FASTEST,
            )
        )
    if not problem.loses_messages:
        rungs.append(
            Rung(
                Program.RATE_DESCENT,
                "block_diagonal",
                _after(previous) + "the margin program at λ = 1, then at half the best certified λ, down to the rate"
                f" floor: at most {steps} solves, a step that certifies nothing better halved (in log λ) until it"
                f" is within {tolerance:g}; of the verified steps, the least ρ(S) is kept",
                Stage.FASTEST,
            )
        )
    fallback = "if the rate descent certified nothing: " if not problem.loses_messages else _after(previous)
    rungs += _robust_start(Stage.FASTEST, 1.0, False, fallback)
    rungs += [
        Rung(
            Program.BISECTION,
            "block_diagonal",
            f"{'if the rate descent certified nothing, after the robust start: ' if not problem.loses_messages else ''}"
            "bisection on the certified λ down to the rate floor, to a"
            f" {tolerance:g} relative bracket in at most {steps} steps",
            Stage.FASTEST,
        ),
        Rung(
            Program.BISECTION_RETRY,
            "block_diagonal",
            "if a bisection step fails numerically: the same λ once more in the best Q's coordinates",
            Stage.FASTEST,
        ),
    ]
    if stacked <= POLISH_MAX_STACKED and not problem.loses_messages:  # the polish lowers ρ(S), not the lossy ρ(T_p)
        rungs.append(
            Rung(
                Program.POLISH,
                "full",
                f"BFGS on ρ(S) (N·n_x ≤ {POLISH_MAX_STACKED}), kept only if verified and better in ρ(S) and λ",
                Stage.FASTEST,
            )
        )
    return rungs


def _min_variance(problem: Problem, limits: DesignLimits, previous: bool) -> list[Rung]:
    rungs = _robust_start(Stage.MIN_VARIANCE, problem.options.rate or 1.0, True, _after(previous))
    reason = "the min-variance SDP (the robust start's design stays a candidate; the lower exact MSE is kept)"
    rungs += [
        Rung(Program.MIN_VARIANCE, "block_diagonal", reason, Stage.MIN_VARIANCE),
        Rung(
            Program.MIN_VARIANCE_RESCALED,
            "block_diagonal",
            "if it gave no verified design: the same, rescaled by the start's Q",
            Stage.MIN_VARIANCE,
        ),
    ]
    if problem.loses_messages or problem.stacked_states > DESCENT_MAX_STACKED:
        # the descent lowers the MSE without loss, not the lossy MSE options.link_loss asks for
        why = "lost messages" if problem.loses_messages else f"N·n_x > {DESCENT_MAX_STACKED}"
        what = f"if still none: the same with SCS ({why}: no descent on the exact MSE)"
        return [*rungs, Rung(Program.MIN_VARIANCE_SCS, "block_diagonal", what, Stage.MIN_VARIANCE)]
    rate = problem.options.rate
    keeps = f"ρ(S) ≤ {rate:g}, certified" if rate is not None else f"ρ(S) ≤ max({DESCENT_RADIUS:g}, its start's)"
    what = (
        f"BFGS on the exact MSE over the structured gains from the kept design (N·n_x ≤ {DESCENT_MAX_STACKED},"
        f" {keeps}; in place of the SCS retry), certified afresh by a full Q; kept only if verified and of"
        " lower exact MSE"
    )
    return [*rungs, Rung(Program.MIN_VARIANCE_DESCENT, "full", what, Stage.MIN_VARIANCE)]


def _algorithm_1(problem: Problem, limits: DesignLimits, previous: bool) -> list[Rung]:
    rungs: list[Rung] = []
    lmi = "the starting LMI (iter_LMI) of Algorithm 1, as in the paper"
    if problem.options.start == "block_diagonal":
        rungs = _robust_start(Stage.ALGORITHM_1, 1.0, True, _after(previous))
        rungs[0] = replace(rungs[0], reason=rungs[0].reason + " as the complementary start P_0 = Q_0⁻¹")
        lmi = "if the block-diagonal start gave no verified point: " + lmi
    rungs += [
        Rung(Program.LMI_START, "full", lmi, Stage.ALGORITHM_1),
        Rung(
            Program.CCL,
            "full",
            "while ‖Q_k P_k − I‖ > options.tolerance (at most options.max_iterations): the CCL step 𝒫_k,"
            " stopping early once the NMI holds",
            Stage.ALGORITHM_1,
        ),
    ]
    return rungs


_STAGE_RUNGS = {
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
    if options.objective == "min_variance" and problem.noise is None:
        errors.append(
            FieldError(
                "options.noise",
                "options.objective 'min_variance' needs options.noise: the process and measurement"
                " noise covariances whose steady-state error variance it minimises",
            )
        )
    return errors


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
    return []


def run_limits(options: DesignOptions, default: DesignLimits, accepted: DesignLimits) -> DesignLimits:
    """The limits a stored design runs under (the service's policy). An explicit choice (``lyapunov`` full or
    block_diagonal) was accepted at submission under the limits then in force, so it runs whatever its size
    (the ``accepted`` limits); ``auto`` keeps the ``default`` thresholds for which rung is affordable."""
    if options.lyapunov == "full":
        return replace(default, max_full_stacked_states=accepted.max_full_stacked_states)
    if options.lyapunov == "block_diagonal":
        return replace(default, max_block_diagonal_stacked_states=accepted.max_block_diagonal_stacked_states)
    return default
