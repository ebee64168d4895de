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


class _Parametrisation:
    """θ = (vec L_1, …, vec L_N, vec M_1, …, vec M_E); W stays as given."""

    def __init__(self, problem: Problem, gains: Gains):
        self.problem = problem
        self.W = gains.W
        self.shapes = [gain.shape for gain in gains.L] + [gain.shape for gain in gains.M]
        self.base = np.kron(gains.W, problem.A)

    def pack(self, gains: Gains) -> np.ndarray:
        return np.concatenate([gain.ravel() for gain in (*gains.L, *gains.M)])

    def unpack(self, theta: np.ndarray) -> Gains:
        parts, start = [], 0
        for shape in self.shapes:
            size = shape[0] * shape[1]
            parts.append(theta[start : start + size].reshape(shape))
            start += size
        N = self.problem.n_nodes
        return Gains(W=self.W, L=tuple(parts[:N]), M=tuple(parts[N:]))

    def radius_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        problem, n = self.problem, self.problem.n_states
        gains = self.unpack(theta)
        S = error_matrix(problem, gains)
        values, left, right = eig(S, left=True, right=True)
        k = int(np.argmax(np.abs(values)))
        value, u, v = values[k], left[:, k], right[:, k]
        radius = float(abs(value))
        denominator = np.vdot(u, v)  # uᴴv
        if radius == 0 or abs(denominator) < 1e-14:
            return radius, np.zeros_like(theta)
        G = np.real(np.conj(value) / (radius * denominator) * np.outer(np.conj(u), v))  # dρ = ⟨G, dS⟩

        def block(i: int, j: int) -> Matrix:
            return G[i * n : (i + 1) * n, j * n : (j + 1) * n]

        grads = [block(i, i) @ c.T for i, c in enumerate(problem.C)]
        grads += [block(i, j) - block(i, i) for j, i in problem.edges]  # edge j → i: S_ij += M, S_ii −= M
        return radius, np.concatenate([g.ravel() for g in grads])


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
    parametrisation = _Parametrisation(problem, gains)
    theta = parametrisation.pack(gains)
    best_theta, best = theta, parametrisation.radius_and_gradient(theta)[0]
    previous = best
    for k in range(rounds):
        if stop is not None and stop():
            break
        with np.errstate(all="ignore"):
            outcome = minimize(
                parametrisation.radius_and_gradient,
                theta,
                jac=True,
                method="BFGS",
                options={"maxiter": iterations_per_round, "gtol": 1e-12},
            )
        theta = outcome.x
        radius = parametrisation.radius_and_gradient(theta)[0]
        if radius < best:
            best_theta, best = theta, radius
        if on_round is not None:
            on_round(k, parametrisation.unpack(best_theta), best)
        if not radius < previous * (1 - 1e-3):  # a fresh BFGS round (reset Hessian) no longer helps
            break
        previous = radius
    return parametrisation.unpack(best_theta)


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
