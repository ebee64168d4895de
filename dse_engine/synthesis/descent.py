"""A quasi-Newton descent on a smooth objective with a barrier: BFGS with a weak Wolfe line search.

:func:`descend` knows nothing of observers: it takes a callable θ ↦ (f(θ), ∇f(θ)) that returns f = ∞ outside
the region where it is defined (for the MSE descent, ρ(S) ≥ the search's limit), and a starting point.

- **Scaling**: the first inverse-Hessian estimate is the caller's ``metric`` (for the MSE, the block
  metric of :mod:`dse_engine.synthesis.variance_descent`), else the identity rescaled after the
  first step by sᵀy/yᵀy. On stiff plants the gains' entries span decades and the identity's steps are
  wrong by orders of magnitude: the metric makes the first steps of the right size.
- **Memory**: the inverse-Hessian estimate is a dense matrix (BFGS) unless ``memory`` is given; then it is
  the last ``memory`` steps' pairs (s, y) on top of the metric (L-BFGS, the two-loop recursion), and the
  metric may be an operator (a callable v ↦ H₀v): with 10⁵ gains a dense estimate would take 80 GB.
- **Line search**: a weak Wolfe step from the full quasi-Newton step, by bracketing and bisection (at most
  :data:`BACKTRACKS` trials); a trial point where f = ∞ (outside the region) is too long a step, so every
  iterate stays inside. The BFGS update is skipped when the curvature sᵀy is not positive.
- **Stopping**: the relative gradient norm ‖∇f‖·‖θ‖/|f| ≤ ``tolerance`` (the change of f relative to f
  per relative change of θ); else the budget (``iterations``, ``evaluations``); else a line search that
  finds no lower point even after a restart from the metric (f is then at its rounding floor along every
  step tried); else the caller's ``stop``. The report says which, with the counts and the figures.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]
Metric = np.ndarray | Callable[[np.ndarray], np.ndarray]  # H₀, dense or as an operator v ↦ H₀v

TOLERANCE = 1e-6  # relative gradient norm at which the descent has converged
BACKTRACKS = 40  # halvings of a step before the line search gives up (2⁻⁴⁰ ≈ 10⁻¹²)
ARMIJO = 1e-4  # sufficient decrease: f(θ + αd) ≤ f(θ) + ARMIJO·α·∇fᵀd
CURVATURE = 0.9  # weak Wolfe curvature: ∇f(θ + αd)ᵀd ≥ CURVATURE·∇fᵀd, so BFGS learns the curvature


@dataclass(frozen=True)
class DescentReport:
    """What :func:`descend` did: the best point, its value and relative gradient norm, the counts, why it stopped."""

    theta: np.ndarray
    value: float
    start_value: float
    gradient_norm: float  # relative: ‖∇f‖·‖θ‖/|f| at ``theta``
    iterations: int
    evaluations: int
    reason: str  # "converged", "iterations", "evaluations", "line search", "stopped"

    def describe(self) -> str:
        """One sentence for a history note."""
        why = {
            "converged": "the relative gradient norm reached its tolerance",
            "iterations": "the iteration budget was spent",
            "evaluations": "the evaluation budget was spent",
            "line search": "no step along the search direction lowered the objective (its rounding floor)",
            "stopped": "a stop was requested",
        }[self.reason]
        return (
            f"{self.iterations} iterations ({self.evaluations} evaluations), objective {self.start_value:.10g} →"
            f" {self.value:.10g}, relative gradient norm {self.gradient_norm:.2g}; stopped because {why}"
        )


def relative_gradient_norm(theta: np.ndarray, value: float, gradient: np.ndarray) -> float:
    """‖∇f‖·‖θ‖/|f| (‖∇f‖ itself where θ = 0 or f = 0)."""
    scale = max(float(np.linalg.norm(theta)), 1.0 if not np.any(theta) else 0.0)
    return float(np.linalg.norm(gradient)) * scale / (abs(value) if value else 1.0)


def _wolfe_step(
    objective: Objective, theta: np.ndarray, value: float, direction: np.ndarray, slope: float, budget: int
) -> tuple[tuple[np.ndarray, float, np.ndarray] | None, int]:
    """A step along ``direction`` meeting the weak Wolfe conditions, by bracketing and bisection (Lewis–Overton):
    a trial where f = ∞ or f does not decrease enough is too long, one whose slope is still steep is too short.
    Returns the accepted (θ, f, ∇f), the last sufficiently decreasing trial if the bracket closes first (None if
    there is none), and the evaluations spent."""
    low, high, step, spent, best = 0.0, np.inf, 1.0, 0, None
    for _ in range(BACKTRACKS):
        if spent >= budget:
            break
        trial = theta + step * direction
        trial_value, trial_gradient = objective(trial)
        spent += 1
        if not (np.isfinite(trial_value) and trial_value <= value + ARMIJO * step * slope):
            high = step
        else:
            best = (trial, trial_value, trial_gradient)
            if float(trial_gradient @ direction) < CURVATURE * slope:
                low = step
            else:
                return best, spent
        step = (low + high) / 2 if np.isfinite(high) else 2 * low
    return best, spent


class _DenseEstimate:
    """BFGS's inverse-Hessian estimate as a dense matrix, from the metric (or the identity, rescaled once)."""

    def __init__(self, metric: np.ndarray | None, size: int):
        self.initial, self.size = metric, size
        self.reset()

    def reset(self) -> None:
        self.inverse = self.initial.copy() if self.initial is not None else np.eye(self.size)
        self.scaled = self.initial is not None  # the identity is rescaled after the first step

    def direction(self, gradient: np.ndarray) -> np.ndarray:
        return -self.inverse @ gradient

    def update(self, s: np.ndarray, y: np.ndarray, curvature: float) -> None:
        if not self.scaled:
            self.inverse *= curvature / float(y @ y)
            self.scaled = True
        rho = 1.0 / curvature
        Hy = self.inverse @ y
        self.inverse += (rho * rho * float(y @ Hy) + rho) * np.outer(s, s) - rho * (np.outer(Hy, s) + np.outer(s, Hy))


class _LimitedEstimate:
    """L-BFGS: the last ``memory`` pairs (s, y) on top of H₀ (the metric, or the identity scaled by sᵀy/yᵀy)."""

    def __init__(self, metric: Metric | None, memory: int):
        if isinstance(metric, np.ndarray):
            dense = metric
            metric = lambda v: dense @ v  # noqa: E731
        self.metric, self.memory = metric, memory
        self.reset()

    def reset(self) -> None:
        self.pairs: list[tuple[np.ndarray, np.ndarray, float]] = []
        self.gamma = 1.0

    def _initial(self, v: np.ndarray) -> np.ndarray:
        return self.metric(v) if self.metric is not None else self.gamma * v

    def direction(self, gradient: np.ndarray) -> np.ndarray:
        q, alphas = gradient.copy(), []
        for s, y, rho in reversed(self.pairs):
            alpha = rho * float(s @ q)
            q -= alpha * y
            alphas.append(alpha)
        r = self._initial(q)
        for (s, y, rho), alpha in zip(self.pairs, reversed(alphas), strict=True):
            r += (alpha - rho * float(y @ r)) * s
        return -r

    def update(self, s: np.ndarray, y: np.ndarray, curvature: float) -> None:
        self.pairs.append((s, y, 1.0 / curvature))
        if len(self.pairs) > self.memory:
            self.pairs.pop(0)
        self.gamma = curvature / float(y @ y)


def descend(
    objective: Objective,
    theta: np.ndarray,
    *,
    metric: Metric | None = None,
    memory: int | None = None,
    tolerance: float = TOLERANCE,
    iterations: int = 500,
    evaluations: int = 5000,
    stop: Callable[[], bool] | None = None,
) -> DescentReport:
    """Minimise ``objective`` from ``theta`` (where it must be finite) by BFGS with a weak Wolfe line search.

    ``metric`` is the first inverse-Hessian estimate (symmetric positive definite), the identity if None;
    ``memory``: keep that many step pairs instead of a dense estimate (L-BFGS; ``metric`` may then be an
    operator). The best point met is returned, never one of higher value than the start.
    """
    theta = np.array(theta, dtype=float)
    value, gradient = objective(theta)
    count = 1
    if not np.isfinite(value):
        raise ValueError("descend: the objective is not finite at the start")
    if memory is None and metric is not None and not isinstance(metric, np.ndarray):
        raise ValueError("descend: a metric given as an operator needs memory (L-BFGS)")
    start_value = value
    estimate = _DenseEstimate(metric, theta.size) if memory is None else _LimitedEstimate(metric, memory)
    reason, iteration, restarted = "iterations", 0, False
    while True:
        norm = relative_gradient_norm(theta, value, gradient)
        if norm <= tolerance:
            reason = "converged"
            break
        if iteration >= iterations:
            reason = "iterations"
            break
        if stop is not None and stop():
            reason = "stopped"
            break
        direction = estimate.direction(gradient)
        slope = float(gradient @ direction)
        if not slope < 0:  # the estimate lost positive definiteness to rounding: restart from the metric
            estimate.reset()
            direction = estimate.direction(gradient)
            slope = float(gradient @ direction)
        accepted, spent = _wolfe_step(objective, theta, value, direction, slope, evaluations - count)
        count += spent
        if accepted is None:
            if count >= evaluations:
                reason = "evaluations"
                break
            if restarted:
                reason = "line search"
                break
            restarted = True  # once: from the metric, whose steps are of the right scale
            estimate.reset()
            continue
        restarted = False
        trial, trial_value, trial_gradient = accepted
        s, y = trial - theta, trial_gradient - gradient
        theta, value, gradient = trial, trial_value, trial_gradient
        iteration += 1
        curvature = float(s @ y)
        if curvature > 1e-12 * float(np.linalg.norm(s) * np.linalg.norm(y)):
            estimate.update(s, y, curvature)
    return DescentReport(
        theta=theta,
        value=value,
        start_value=start_value,
        gradient_norm=relative_gradient_norm(theta, value, gradient),
        iterations=iteration,
        evaluations=count,
        reason=reason,
    )
