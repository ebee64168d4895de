"""The mean-square stability boundary of given gains over the failure and recovery rates of bursty loss.

Every edge carries the same Gilbert–Elliott chain (a = p_fail, b = p_recover; :mod:`dse_engine.model.loss_model`)
and ρ(a, b) is the exact spectral radius of the Markov jump system's second-moment map
(:mod:`dse_engine.checks.markov_loss`); the errors are mean-square stable iff ρ < 1 (the critical curve of Wu,
Shi, Anderson and Johansson, IEEE TAC 2018, here for fixed distributed gains).

:func:`critical_curve`: for each b, the critical a, the first crossing of ρ = 1 from a = 0 (where ρ = ρ(S)²).
ρ is evaluated at FAIL_GRID and the bracket of the first unstable point is narrowed by bisection on log a to a
relative width RELATIVE_TOLERANCE; the stable end is reported (1 when stable at a = 1). When a node's
in-edges, all bad, stay bad with probability (1 − b)^|N_i| and (1 − b)^|N_i| ρ(A + L_iC_i)² ≥ 1, no a > 0 is
stable (the loss floor's argument, :mod:`dse_engine.checks.loss`) and the critical a is 0 without any ρ.
:func:`radius_grid`: ρ on a grid of (a, b), each point warm-started from its neighbour's Perron tuple.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dse_engine.checks.evaluation import Evaluation, evaluate, in_degrees, spectral_radius
from dse_engine.checks.markov_loss import MarkovLoss
from dse_engine.model.gains import GainsLike
from dse_engine.model.loss_model import EdgeChains, GilbertElliott
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem

FAIL_GRID = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)  # a examined for the first crossing; below 1e-4 it is not sought
RELATIVE_TOLERANCE = 0.01


@dataclass(frozen=True)
class CriticalCurve:
    """For each ``p_recover`` b, the critical ``p_fail`` a: mean-square stable at every a examined up to it.

    ``p_fail`` 1: stable at a = 1; 0: unstable for every a > 0 (proved, without ρ); None: not found, ``notes``
    says why. ``evaluations`` counts the spectral radii computed.
    """

    p_recover: list[float]
    p_fail: list[float | None]
    notes: list[str] = field(default_factory=list)
    evaluations: int = 0

    def to_dict(self) -> dict:
        return {"p_recover": self.p_recover, "p_fail": self.p_fail, "notes": self.notes}


class _Radii:
    """ρ(a, b) with the same chain on every edge, warm-started from the last Perron tuple."""

    def __init__(self, problem: Problem, evaluation: Evaluation):
        self.problem, self.evaluation = problem, evaluation
        self.start: Matrix | None = None
        self.count = 0

    def __call__(self, a: float, b: float) -> tuple[float | None, str | None]:
        chains = EdgeChains.uniform(len(self.problem.edges), GilbertElliott(a, b))
        if not chains.has_memory:  # a + b = 1 (or a = 0): independent loss, today's map
            self.count += 1
            return self.evaluation.loss_radius(chains)
        markov = MarkovLoss(self.evaluation.moment, chains)
        self.count += 1
        radius = markov.radius(self.start)
        if radius.vector is not None:
            self.start = radius.vector
        return radius.value, radius.reason


def open_loop_growth(problem: Problem, evaluation: Evaluation, p_recover: float) -> float:
    """max_i (1 − b)^|N_i| ρ(A + L_iC_i)²: at or above 1, no a > 0 is mean-square stable."""
    growth = 0.0
    for L, C, degree in zip(evaluation.gains.L, problem.C, in_degrees(problem), strict=True):
        if degree:
            growth = max(growth, (1 - p_recover) ** degree * spectral_radius(problem.A + L @ C) ** 2)
    return growth


def critical_curve(problem: Problem, gains: GainsLike | Evaluation, p_recover: Sequence[float]) -> CriticalCurve:
    """The critical p_fail at each p_recover in (0, 1] (module docstring)."""
    evaluation = evaluate(problem, gains)
    radii = _Radii(problem, evaluation)
    critical: list[float | None] = []
    notes: list[str] = []
    for b in p_recover:
        value, note = _critical(problem, evaluation, radii, float(b))
        critical.append(value)
        if note:
            notes.append(f"p_recover {b:g}: {note}")
    return CriticalCurve([float(b) for b in p_recover], critical, notes, radii.count)


def _critical(problem: Problem, evaluation: Evaluation, radii: _Radii, b: float) -> tuple[float | None, str | None]:
    if not evaluation.spectral_radius < 1:
        return None, "the errors are not stable without loss (ρ(S) ≥ 1)"
    if open_loop_growth(problem, evaluation, b) >= 1:
        return 0.0, None
    stable = 0.0
    for a in FAIL_GRID:
        radius, reason = radii(a, b)
        if radius is None:
            return None, reason
        if not radius < 1:
            break
        stable = a
    else:
        return 1.0, None
    if stable == 0.0:
        return None, f"unstable already at p_fail = {FAIL_GRID[0]:g}, the least examined"
    unstable = a
    while unstable - stable > RELATIVE_TOLERANCE * stable:
        middle = float(np.sqrt(stable * unstable))
        radius, reason = radii(middle, b)
        if radius is None:
            return None, reason
        stable, unstable = (middle, unstable) if radius < 1 else (stable, middle)
    return stable, None


def radius_grid(
    problem: Problem, gains: GainsLike | Evaluation, p_fail: Sequence[float], p_recover: Sequence[float]
) -> Matrix:
    """ρ at every (p_fail, p_recover), shaped (len(p_recover), len(p_fail)); NaN where it is not found."""
    evaluation = evaluate(problem, gains)
    radii = _Radii(problem, evaluation)
    grid = np.full((len(p_recover), len(p_fail)), np.nan)
    for row, b in enumerate(p_recover):
        columns = range(len(p_fail)) if row % 2 == 0 else reversed(range(len(p_fail)))  # a neighbour warm-starts
        for column in columns:
            radius, _ = radii(float(p_fail[column]), float(b))
            if radius is not None:
                grid[row, column] = radius
    return grid
