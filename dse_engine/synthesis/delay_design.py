"""Gains for late messages: a local search on the delayed error system of :mod:`dse_engine.checks.delays`.

The delayed error system z(t+1) = Z z(t) + G (w, v) is linear in the gains (L_i, M_ij; W fixed), so a gradient
on Z and G pulls back to θ (:class:`StructuredGains`' vector): L_i enters Z's block (i, i) of e(t) as L_iC_i and
G's rows i as L_i on v_i; M_ij (edge j → i, delay d) enters −M_ij at (i, i), M_ij A^d at e_j(t − d) and M_ij A^s
at each stored w(t−1−s), s < d. Two searches, both by :func:`~dse_engine.synthesis.descent.descend`:

1. **Stabilise**: BFGS on ρ(Z) (as :mod:`dse_engine.synthesis.polish` does on ρ(S)) until ρ(Z) ≤ STABLE_RADIUS,
   from gains designed without delays (on G_b with every message 3 steps late they have ρ(Z) = 1.42).
2. **Lower the MSE** (with a noise model): J = tr Cov e(t) = tr(G Ψ Gᵀ X), X = ZᵀXZ + P (P keeps e(t)), with
   dJ = 2 tr(X Z Σ dZᵀ) + 2 tr(X G Ψ dGᵀ); J = ∞ where ρ(Z) ≥ 1, so every iterate is stable.

What it returns is judged by :func:`~dse_engine.checks.delays.delay_figures` alone (ρ(Z), a rounding-checked
Stein certificate, the exact MSE): a search that ends above ρ = 1 proves nothing, and says so.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import eig

from dse_engine.checks.delays import (
    DelayedErrorSystem,
    DelayFigures,
    delay_figures,
    delayed_error_system,
    stationary_covariance,
)
from dse_engine.model.gains import Gains, GainsLike, as_gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem
from dse_engine.synthesis.descent import DescentReport, Objective, descend
from dse_engine.synthesis.ladder import DELAY_STABLE_RADIUS
from dse_engine.synthesis.structured_gains import StructuredGains
from dse_engine.synthesis.variance_descent import _metric

STABLE_RADIUS = DELAY_STABLE_RADIUS  # the stabilising search stops once ρ(Z) is this far inside the unit circle
ITERATIONS = 300  # of each search
RADIUS_SEARCH = "spectral radius of the delayed error system"
MSE_SEARCH = "steady-state MSE of the delayed error system"
EVALUATIONS = 3000
STEP_FRACTION = 0.01


class DelayedGains:
    """θ ↦ the delayed error system, and gradients on (Z, G) pulled back to θ."""

    def __init__(self, problem: Problem, W: Matrix, delays: Sequence[int]):
        self.problem, self.delays = problem, tuple(int(d) for d in delays)
        self.vector = StructuredGains(problem, W)
        n, D = problem.n_states, max(self.delays, default=0)
        self.errors = problem.n_nodes * n
        self.stored = (D + 1) * self.errors
        self.powers = [np.linalg.matrix_power(problem.A, s) for s in range(D + 1)]
        self.outputs = np.cumsum([problem.n_states, *(c.shape[0] for c in problem.C)])  # v_i's columns in G

    def system(self, theta: np.ndarray) -> DelayedErrorSystem:
        return delayed_error_system(self.problem, self.vector.unpack(theta), self.delays)

    def pull_back(self, on_Z: Matrix, on_G: Matrix | None = None) -> np.ndarray:
        """∂f/∂θ from ∂f/∂Z (and ∂f/∂G): df = ⟨on_Z, dZ⟩ + ⟨on_G, dG⟩."""
        problem, n = self.problem, self.problem.n_states

        def rows(i: int) -> slice:
            return slice(i * n, (i + 1) * n)

        grads = []
        for i, c in enumerate(problem.C):
            grad = on_Z[rows(i), rows(i)] @ c.T
            if on_G is not None:
                grad = grad + on_G[rows(i), self.outputs[i] : self.outputs[i + 1]]
            grads.append(grad)
        for (j, i), d in zip(problem.edges, self.delays, strict=True):
            grad = -on_Z[rows(i), rows(i)]
            column = d * self.errors + j * n
            grad = grad + on_Z[rows(i), column : column + n] @ self.powers[d].T
            for s in range(d):
                column = self.stored + s * n
                grad = grad + on_Z[rows(i), column : column + n] @ self.powers[s].T
            grads.append(grad)
        return np.concatenate([g.ravel() for g in grads])

    def radius_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """ρ(Z) and its gradient (almost everywhere; see :mod:`dse_engine.synthesis.polish`)."""
        Z = self.system(theta).transition
        values, left, right = eig(Z, left=True, right=True)
        k = int(np.argmax(np.abs(values)))
        value, u, v = values[k], left[:, k], right[:, k]
        radius, denominator = float(abs(value)), np.vdot(u, v)
        if radius == 0 or abs(denominator) < 1e-14:
            return radius, np.zeros_like(theta)
        on_Z = np.real(np.conj(value) / (radius * denominator) * np.outer(np.conj(u), v))
        return radius, self.pull_back(on_Z)

    def mse_objective(self, noise: Noise) -> Objective:
        """θ ↦ (J, ∂J/∂θ), J = tr Cov e(t) of the delayed system under ``noise``; ∞ where ρ(Z) ≥ 1."""
        n_v = self.outputs[-1] - self.outputs[0]
        psi = np.zeros((self.problem.n_states + n_v,) * 2)
        psi[: self.problem.n_states, : self.problem.n_states] = noise.process
        psi[self.problem.n_states :, self.problem.n_states :] = noise.stacked_measurement()

        def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
            system = self.system(theta)
            Z, G = system.transition, system.noise_input
            if not np.max(np.abs(np.linalg.eigvals(Z))) < 1:
                return np.inf, np.zeros_like(theta)
            keep = np.zeros(Z.shape[0])
            keep[: self.errors] = 1.0
            sigma = stationary_covariance(Z, G @ psi @ G.T)
            adjoint = stationary_covariance(Z.T, np.diag(keep))
            if sigma is None or adjoint is None:
                return np.inf, np.zeros_like(theta)
            value = float(np.trace(sigma[: self.errors, : self.errors]))
            return value, self.pull_back(2 * adjoint @ Z @ sigma, 2 * adjoint @ G @ psi)

        return objective


@dataclass(frozen=True)
class DelayDesign:
    """Gains searched for the delays, what each search did, and the figures of the gains returned."""

    gains: Gains
    figures: DelayFigures
    searches: tuple[tuple[str, DescentReport], ...]

    @property
    def verified(self) -> bool:
        return self.figures.stable and self.figures.certified


def design_for_delays(
    problem: Problem,
    start: GainsLike,
    delays: Sequence[int],
    noise: Noise | None = None,
    *,
    objective: str = "feasible",
    stop: Callable[[], bool] | None = None,
) -> DelayDesign:
    """Gains for ``delays`` (one per edge of ``problem.edges``) from ``start`` (W kept).

    The delayed error system is first made stable (ρ(Z) ≤ STABLE_RADIUS); then ``objective`` "min_variance"
    lowers its exact MSE under ``noise`` (problem.noise by default), "fastest" its spectral radius, and
    "feasible" keeps the stable gains. The figures are recomputed from the gains returned.
    """
    start = as_gains(problem, start)
    noise = problem.noise if noise is None else noise
    structure = DelayedGains(problem, start.W, delays)
    theta = structure.vector.pack(start)
    searches: list[tuple[str, DescentReport]] = []

    def search(name: str, function: Objective, theta: np.ndarray, until: Callable[[], bool] | None) -> np.ndarray:
        metric = _first_metric(problem, structure, function, theta)
        report = descend(function, theta, metric=metric, iterations=ITERATIONS, evaluations=EVALUATIONS, stop=until)
        searches.append((name, report))
        return report.theta

    radius = _RadiusSearch(structure)
    if objective == "fastest":
        theta = search(RADIUS_SEARCH, radius, theta, stop)
    elif radius(theta)[0] > STABLE_RADIUS:
        theta = search(RADIUS_SEARCH, radius, theta, lambda: radius.lowest <= STABLE_RADIUS or bool(stop and stop()))
    if objective == "min_variance" and noise is not None and radius(theta)[0] < 1:
        theta = search(MSE_SEARCH, structure.mse_objective(noise), theta, stop)
    gains = structure.vector.unpack(theta)
    return DelayDesign(gains, delay_figures(problem, gains, delays, noise), tuple(searches))


def _first_metric(
    problem: Problem,
    structure: DelayedGains,
    objective: Objective,
    theta: np.ndarray,
) -> Matrix:
    """The first inverse-Hessian estimate: the MSE descent's block metric of the gains without delays (their
    entries span decades: G_b's reach 10⁴, and the identity's steps are then wrong by orders of magnitude), or
    the identity where that is not available, scaled so that the first step moves θ by STEP_FRACTION of ‖θ‖."""
    metric = _metric(problem, structure.vector, theta) if problem.noise is not None else None
    if metric is None:
        metric = np.eye(theta.size)
    _, gradient = objective(theta)
    step = float(np.linalg.norm(metric @ gradient))
    scale = STEP_FRACTION * max(float(np.linalg.norm(theta)), 1.0) / step if step > 0 else 1.0
    return scale * metric


class _RadiusSearch:
    """ρ(Z) and its gradient, remembering the lowest ρ(Z) evaluated (the stabilising search stops on it)."""

    def __init__(self, structure: DelayedGains):
        self.structure, self.lowest = structure, np.inf

    def __call__(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        radius, gradient = self.structure.radius_and_gradient(theta)
        self.lowest = min(self.lowest, radius)
        return radius, gradient
