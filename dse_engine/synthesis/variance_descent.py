"""Local descent of the exact steady-state MSE J = tr Σ_e over the structured gains (L_i, M_ij; W fixed).

The min-variance SDP minimises a bound tr(VQ) with a block-diagonal Q; where the best Q for the
exact MSE is far from block-diagonal, its gains are not a local optimum of J itself. J is smooth
wherever ρ(S) < 1, with an adjoint gradient: Σ_e = SΣ_eSᵀ + V and X = SᵀXS + I give
J = tr(VX) and

    dJ = 2 tr(X S Σ_e dSᵀ) + tr(X dV),    dV_ii = d(L_iΣ_iL_iᵀ),

so ∂J/∂S = 2XSΣ_e (pulled back to the gains by :class:`StructuredGains`) and ∂J/∂L_i gains
2X_iiL_iΣ_i from the measurement noise. BFGS runs on log J (scale-free: the paper's G_b has
J ≈ 10⁷); a step that leaves ρ(S) < ``limit`` is rejected (J = ∞ there), and J → ∞ as ρ(S) → 1,
so the search stays stable. The gains it returns carry no Lyapunov matrix: :func:`certify` gives
them one, X for S/μ, whose bound tr(VX)/δ is the exact MSE when μ = 1.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov
from scipy.optimize import minimize

from dse_engine.checks.performance import noise_covariance
from dse_engine.checks.verification import certified_rate, lyapunov_certificate, spectral_radius
from dse_engine.model.gains import Gains, error_matrix
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.structured_gains import StructuredGains

ITERATIONS = 200  # BFGS iterations at most: each costs two Stein solves of size N·n_x


def exact_mse_and_gradient(problem: Problem, gains: Gains) -> tuple[float, Gains] | None:
    """J = tr Σ_e of ``gains`` and ∂J/∂(L_i, M_ij) as gains-shaped matrices; None unless ρ(S) < 1."""
    vector = StructuredGains(problem, gains.W)
    value, gradient = _Objective(problem, vector, limit=1.0).mse_and_gradient(vector.pack(gains))
    if not np.isfinite(value):
        return None
    return value, vector.unpack(gradient)


class _Objective:
    """J and ∂J/∂θ at θ, ∞ where ρ(S) ≥ ``limit``."""

    def __init__(self, problem: Problem, vector: StructuredGains, limit: float):
        self.problem, self.vector, self.limit = problem, vector, limit

    def mse_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        problem, n = self.problem, self.problem.n_states
        gains = self.vector.unpack(theta)
        S = error_matrix(problem, gains)
        if not spectral_radius(S) < self.limit:
            return np.inf, np.zeros_like(theta)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LinAlgWarning)
            covariance = solve_discrete_lyapunov(S, noise_covariance(problem, gains))  # Σ_e = SΣ_eSᵀ + V
        covariance = (covariance + covariance.T) / 2
        adjoint = lyapunov_certificate(S)  # X = SᵀXS + I
        value = float(np.trace(covariance))
        if adjoint is None or not (np.isfinite(value) and value > 0):
            return np.inf, np.zeros_like(theta)
        gradient = self.vector.pull_back(2 * adjoint @ S @ covariance)
        start = 0
        for i, (gain, sigma) in enumerate(zip(gains.L, problem.noise.measurement, strict=True)):
            size = gain.size
            block = adjoint[i * n : (i + 1) * n, i * n : (i + 1) * n]
            gradient[start : start + size] += (2 * block @ gain @ sigma).ravel()
            start += size
        return value, gradient

    def log_mse_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        value, gradient = self.mse_and_gradient(theta)
        if not np.isfinite(value):
            return np.inf, gradient
        return float(np.log(value)), gradient / value


def descend(
    problem: Problem,
    gains: Gains,
    *,
    limit: float = 1.0,
    iterations: int = ITERATIONS,
    stop: Callable[[], bool] | None = None,
) -> tuple[Gains, float]:
    """BFGS on log tr Σ_e from ``gains`` (ρ(S) < ``limit`` throughout); the best gains met and their MSE.

    Returns ``gains`` themselves when no step lowers the MSE.
    """
    vector = StructuredGains(problem, gains.W)
    objective = _Objective(problem, vector, limit)
    theta = vector.pack(gains)
    best = [theta, objective.mse_and_gradient(theta)[0]]

    def evaluate(point: np.ndarray) -> tuple[float, np.ndarray]:
        value, gradient = objective.log_mse_and_gradient(point)
        if np.isfinite(value) and np.exp(value) < best[1]:
            best[:] = [point.copy(), float(np.exp(value))]
        return value, gradient

    def halt(_: np.ndarray) -> None:
        if stop is not None and stop():
            raise StopIteration

    with np.errstate(all="ignore"):
        minimize(evaluate, theta, jac=True, method="BFGS", callback=halt, options={"maxiter": iterations})
    return vector.unpack(best[0]), best[1]


def certify(S: Matrix, rate: float | None = None) -> Matrix | None:
    """A full Q for the descended gains: X solving X − (S/μ)ᵀX(S/μ) = I, so that SᵀXS ⪯ μ²X.

    Without a required ``rate``, μ = 1: then X − SᵀXS = I and the bound tr(VX)/δ is the exact MSE
    (X = Σ_t (Sᵗ)ᵀSᵗ). With one, μ between ρ(S) and the rate, the largest that certifies it after the
    rounding allowance of :func:`certified_rate`. None when no μ gives a certificate.
    """
    if rate is None:
        return lyapunov_certificate(S)
    radius = spectral_radius(S)
    for fraction in (0.99, 0.9, 0.5):
        mu = radius + fraction * (rate - radius)
        X = lyapunov_certificate(S / mu)
        certified = certified_rate(S, X) if X is not None else None
        if certified is not None and certified <= rate:
            return X
    return None
