"""The exact steady-state MSE with lost messages, from the second moment of the error.

With λ_k(t) ~ Bernoulli(p_k) the indicator that edge k's message is lost, the error
obeys e(t+1) = (S + Σ_k λ_k(t) G_k) e(t) + F ξ(t), where G_k adds K_k (e_i − e_j) to
block i (see :mod:`dse_engine.simulation.stochastic`). The λ_k are independent of e(t) and of
each other, so Σ(t) = E[e eᵀ] follows

    Σ(t+1) = S̄ Σ S̄ᵀ + Σ_k p_k (1 − p_k) G_k Σ G_kᵀ + F Ψ Fᵀ,    S̄ = S + Σ_k p_k G_k,

a linear map T of Σ. The errors are mean-square stable iff ρ(T) < 1; the stationary
Σ then solves (I − T) vec Σ = vec(F Ψ Fᵀ). T maps positive semidefinite matrices to
positive semidefinite ones, so ρ(T) < 1 iff X − T(X) = I has a positive definite
solution X (a Lyapunov theorem for positive maps): one linear solve, no eigenvalues.
T is (N·n)² × (N·n)², so this is done densely for small networks only.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag

from dse_engine.model.gains import Gains, error_matrix
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

MAX_STACKED_STATES = 30  # N·n_x; T is then 900 × 900


def loss_operators(problem: Problem, gains: Gains) -> tuple[Matrix, list[Matrix]]:
    """S and G_k, the change of S when edge k's message is lost."""
    n = problem.n_states
    S = error_matrix(problem, gains)
    changes = []
    for j, i in problem.edges:
        coupling = S[i * n : (i + 1) * n, j * n : (j + 1) * n]
        change = np.zeros_like(S)
        change[i * n : (i + 1) * n, i * n : (i + 1) * n] = coupling
        change[i * n : (i + 1) * n, j * n : (j + 1) * n] = -coupling
        changes.append(change)
    return S, changes


def second_moment_map(problem: Problem, gains: Gains, loss: Matrix) -> Matrix:
    """T with vec(T(Σ)) = T vec(Σ), row-major vec."""
    S, changes = loss_operators(problem, gains)
    mean = S + sum((p * G for p, G in zip(loss, changes, strict=True)), np.zeros_like(S))
    T = np.kron(mean, mean)
    for p, G in zip(loss, changes, strict=True):
        if p > 0:
            T += p * (1 - p) * np.kron(G, G)
    return T


def lossy_steady_state_mse(problem: Problem, gains: Gains, noise: Noise | None, loss: Matrix) -> Matrix | None:
    """E‖x − x̂_i‖² in steady state with loss probabilities ``loss`` (one per edge), per node.

    None when the errors are not mean-square stable, or when N·n_x exceeds
    MAX_STACKED_STATES (the dense map would be too large).
    """
    n, N = problem.n_states, problem.n_nodes
    d = n * N
    if d > MAX_STACKED_STATES:
        return None
    T = second_moment_map(problem, gains, np.asarray(loss, dtype=float))
    if not _stable(T, d):
        return None
    if noise is None:
        return np.zeros(N)
    F = np.hstack([np.tile(np.eye(n), (N, 1)), block_diag(*gains.L)])
    Q = F @ block_diag(noise.process, noise.stacked_measurement()) @ F.T
    sigma = np.linalg.solve(np.eye(d * d) - T, Q.reshape(-1)).reshape(d, d)
    return np.array([np.trace(sigma[i * n : (i + 1) * n, i * n : (i + 1) * n]) for i in range(N)])


def _stable(T: Matrix, d: int) -> bool:
    try:
        X = np.linalg.solve(np.eye(d * d) - T, np.eye(d).reshape(-1)).reshape(d, d)
    except np.linalg.LinAlgError:  # ρ(T) = 1 exactly
        return False
    return bool(np.all(np.isfinite(X)) and np.linalg.eigvalsh((X + X.T) / 2)[0] > 0)


def mean_square_stable(problem: Problem, gains: Gains, loss: Matrix) -> bool | None:
    """Whether E‖e(t)‖² stays bounded with these loss probabilities; None for large networks."""
    d = problem.n_states * problem.n_nodes
    if d > MAX_STACKED_STATES:
        return None
    return _stable(second_moment_map(problem, gains, np.asarray(loss, dtype=float)), d)
