"""Local polish of ρ(S) over the structured gains (L_i, M_ij), BFGS on the spectral radius.

ρ(S) is nonsmooth where the largest eigenvalues collide, but almost everywhere
differentiable: for a simple eigenvalue λ with right/left eigenvectors v, u,
dλ = uᴴ dS v / (uᴴ v), so dρ = Re(λ̄/|λ| · uᴴ dS v / (uᴴ v)). BFGS with this
gradient is what HANSO does in its first phase; it often lowers ρ well below
what a Lyapunov certificate of fixed structure can prove. The SDP's Lyapunov
matrix does not carry over, so a polished design is certified afresh by a full
Q (the Stein solution for S/μ with μ a little above ρ) and kept by the caller
only if it verifies and is better.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import eig
from scipy.optimize import minimize

from dse_engine.checks.verification import certified_rate, lyapunov_certificate
from dse_engine.model.gains import Gains, error_matrix
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.structured_gains import StructuredGains


class _RadiusSearch:
    """ρ(S) and its gradient as functions of θ (:class:`StructuredGains`; W stays as given)."""

    def __init__(self, problem: Problem, gains: Gains):
        self.problem = problem
        self.vector = StructuredGains(problem, gains.W)

    def radius_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        S = error_matrix(self.problem, self.vector.unpack(theta))
        values, left, right = eig(S, left=True, right=True)
        k = int(np.argmax(np.abs(values)))
        value, u, v = values[k], left[:, k], right[:, k]
        radius = float(abs(value))
        denominator = np.vdot(u, v)  # uᴴv
        if radius == 0 or abs(denominator) < 1e-14:
            return radius, np.zeros_like(theta)
        G = np.real(np.conj(value) / (radius * denominator) * np.outer(np.conj(u), v))  # dρ = ⟨G, dS⟩
        return radius, self.vector.pull_back(G)


def polish(
    problem: Problem,
    gains: Gains,
    *,
    rounds: int = 8,
    iterations_per_round: int = 25,
    on_round: Callable[[int, Gains, float], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> Gains:
    """BFGS on ρ(S) from ``gains`` in rounds; returns the best gains seen (maybe ``gains`` itself).

    ``on_round(k, gains, ρ)`` reports each round so that progress is visible.
    """
    search = _RadiusSearch(problem, gains)
    theta = search.vector.pack(gains)
    best_theta, best = theta, search.radius_and_gradient(theta)[0]
    previous = best
    for k in range(rounds):
        if stop is not None and stop():
            break
        with np.errstate(all="ignore"):
            outcome = minimize(
                search.radius_and_gradient,
                theta,
                jac=True,
                method="BFGS",
                options={"maxiter": iterations_per_round, "gtol": 1e-12},
            )
        theta = outcome.x
        radius = search.radius_and_gradient(theta)[0]
        if radius < best:
            best_theta, best = theta, radius
        if on_round is not None:
            on_round(k, search.vector.unpack(best_theta), best)
        if not radius < previous * (1 - 1e-3):  # a fresh BFGS round (reset Hessian) no longer helps
            break
        previous = radius
    return search.vector.unpack(best_theta)


def full_certificate(S: Matrix, radius: float | None = None) -> Matrix | None:
    """A full Q proving the smallest rate among μ = ρ + f·(1 − ρ): the Stein solution for S/μ.

    (S/μ)ᵀX(S/μ) = X − I gives SᵀXS ⪯ μ²X; the rate is then re-computed from X. ``radius`` is ρ(S) if known.
    """
    radius = float(np.max(np.abs(np.linalg.eigvals(S)))) if radius is None else radius
    best, best_rate = None, np.inf
    for fraction in (0.01, 0.03, 0.1, 0.3):
        mu = radius + fraction * (1 - radius)
        X = lyapunov_certificate(S / mu)
        if X is None:
            continue
        rate = certified_rate(S, X)
        if rate is not None and rate < best_rate:
            best, best_rate = X, rate
    return best
