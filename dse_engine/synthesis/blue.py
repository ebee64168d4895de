"""A start without an SDP: the fixed point of the best linear unbiased combination at each node.

Node i combines the predictions x̂_j(t) of N̄_i = {i} ∪ N_i (the in-neighbours) with its own measurement y_i(t)
as the best linear unbiased estimate of x(t) given their joint error covariance P_N̄ (a block of P, the
covariance of every node's prediction error, m×m with m = N·n):

    x̃_i = Ω_i⁻¹ (Oᵀ P_N̄⁻¹ z + C_iᵀ Σ_i⁻¹ y_i),   Ω_i = Oᵀ P_N̄⁻¹ O + C_iᵀ Σ_i⁻¹ C_i,   x̂_i(t+1) = A x̃_i,

with z the stacked predictions and O = 𝟙 ⊗ I. Its error is e_i(t+1) = A Ω_i⁻¹ Oᵀ P_N̄⁻¹ e_N̄ + A Ω_i⁻¹ C_iᵀ Σ_i⁻¹ v_i − w:
the observer of eq. (observer) with S's row i = A Ω_i⁻¹ Oᵀ P_N̄⁻¹ and L_i = −A Ω_i⁻¹ C_iᵀ Σ_i⁻¹ (its off-diagonal
blocks S_ij = ϖ_ij A + M_ij are free, so any W with the graph's support gives the same S). The joint covariance
then steps as P ← S P Sᵀ + V (V = 𝟙𝟙ᵀ ⊗ Σ_w + blkdiag(L_i Σ_i L_iᵀ)), and the recursion is run to its fixed
point (a steady-state distributed Kalman filter's).

It is a time-varying filter's recursion, not a design with a guarantee: it converges on many plants, not on all,
and its last gains can be unstable. So the caller verifies them like any other; :func:`blue_fixed_point` reports
whether the recursion converged and never claims more. Each step costs, per node, one solve of size
(in-degree + 1)·n and the products of S's block rows with P (S has (in-degree + 1) blocks per row): O(d·n·m²).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem
from dse_engine.model.weights import consensus_weights

ITERATIONS = 3000  # the recursion's budget
TOLERANCE = 1e-11  # converged once ‖P_{k+1} − P_k‖_F ≤ TOLERANCE·‖P_k‖_F
STALL = 200  # steps without a new least change of P after which the recursion is stopped as not converging
JITTER = 1e-6  # relative regularisation of a singular measurement covariance (_definite)
PRIOR_SCALE = 1e3  # the first P: this multiple of the plant's stationary-scale covariance, node errors independent


@dataclass(frozen=True)
class BlueStart:
    """The recursion's last gains (W uniform on each in-neighbourhood), how many steps it took, whether it
    converged, its last relative change of P, and its last P (at the fixed point, the exact steady-state error
    covariance of the gains)."""

    gains: Gains
    iterations: int
    converged: bool
    change: float
    covariance: Matrix

    def describe(self) -> str:
        if self.converged:
            return f"the recursion converged in {self.iterations} steps (relative change of P {self.change:.2g})"
        return (
            f"the recursion did not converge in {self.iterations} steps (relative change of P {self.change:.2g}; it"
            f" stops after {STALL} steps without a new least change); its last gains are used"
        )


def blue_fixed_point(
    problem: Problem,
    noise: Noise | None = None,
    *,
    iterations: int = ITERATIONS,
    tolerance: float = TOLERANCE,
    stop: Callable[[], bool] | None = None,
) -> BlueStart:
    """Iterate the best linear unbiased combination's covariance recursion to its fixed point.

    ``noise`` defaults to the problem's (it must have one: the weights are the noise's). Returns the last gains
    whether or not the recursion converged; they carry no guarantee until verified.
    """
    noise = problem.noise if noise is None else noise
    if noise is None:
        raise ValueError("the best linear unbiased start needs noise covariances")
    n, N = problem.n_states, problem.n_nodes
    A, process = problem.A, noise.process
    groups = [[i, *problem.in_neighbours[i]] for i in range(N)]
    informations, measurement_maps = [], []
    for c, sigma in zip(problem.C, noise.measurement, strict=True):
        weighted = np.linalg.solve(_definite(sigma), c).T if c.shape[0] else np.zeros((n, 0))  # C_iᵀ Σ_i⁻¹
        informations.append(weighted @ c)
        measurement_maps.append(weighted)
    scale = PRIOR_SCALE * max(1.0, float(np.trace(process)) / n)
    P = np.kron(np.eye(N), scale * np.eye(n))
    rows: list[Matrix] = []
    gains_L: list[Matrix] = []
    change, done, steps = np.inf, False, 0
    least, least_at = np.inf, 0  # the least change of P so far, and its step
    while steps < iterations and steps - least_at < STALL:
        steps += 1
        try:
            combined = [
                _combination(P, group, n, A, informations[i], measurement_maps[i]) for i, group in enumerate(groups)
            ]
        except np.linalg.LinAlgError:
            break  # a diverging recursion left Ω_i singular: the last gains stand (the first P is positive definite)
        rows, gains_L = [row for row, _ in combined], [gain for _, gain in combined]
        following = _step(P, rows, groups, gains_L, noise, N, n)
        change = float(np.linalg.norm(following - P) / max(np.linalg.norm(P), np.finfo(float).tiny))
        P = following
        if not np.all(np.isfinite(P)):
            break
        if change <= tolerance:
            done = True
            break
        if change < least:
            least, least_at = change, steps
        if stop is not None and stop():
            break
    return BlueStart(_gains(problem, rows, gains_L, groups), steps, done, change, P)


def _definite(sigma: Matrix) -> Matrix:
    """Σ_i, or where it is singular (noise-free measurements) Σ_i + JITTER·max(1, ‖Σ_i‖)·I: the recursion needs
    Σ_i⁻¹, and its gains are a start that is verified and measured with the true noise anyway."""
    try:
        np.linalg.cholesky(sigma)
        return sigma
    except np.linalg.LinAlgError:
        return sigma + JITTER * max(1.0, float(np.abs(sigma).max(initial=0.0))) * np.eye(sigma.shape[0])


def _combination(
    P: Matrix, group: list[int], n: int, A: Matrix, information: Matrix, measurement_map: Matrix
) -> tuple[Matrix, Matrix]:
    """Row i of S (its blocks over ``group``, n × |group|·n) and L_i, from the joint covariance P."""
    index = np.concatenate([np.arange(j * n, (j + 1) * n) for j in group])
    block = P[np.ix_(index, index)]
    block = (block + block.T) / 2
    O = np.tile(np.eye(n), (len(group), 1))  # noqa: E741 -- the paper's 𝟙 ⊗ I
    try:
        factor = cho_factor(block, check_finite=False)
        weighted = cho_solve(factor, O, check_finite=False).T  # Oᵀ P_N̄⁻¹
    except LinAlgError:
        weighted = (np.linalg.pinv(block, hermitian=True) @ O).T
    omega = weighted @ O + information
    omega = (omega + omega.T) / 2
    row = A @ np.linalg.solve(omega, weighted)
    gain = -A @ np.linalg.solve(omega, measurement_map)
    return row, gain


def _step(
    P: Matrix, rows: list[Matrix], groups: list[list[int]], gains_L: list[Matrix], noise: Noise, N: int, n: int
) -> Matrix:
    """S P Sᵀ + V, with S given by its block rows (S has |group| nonzero blocks per row)."""
    SP = np.zeros_like(P)
    for i, (row, group) in enumerate(zip(rows, groups, strict=True)):
        for k, j in enumerate(group):
            SP[i * n : (i + 1) * n] += row[:, k * n : (k + 1) * n] @ P[j * n : (j + 1) * n]
    following = np.kron(np.ones((N, N)), noise.process)
    for i, (row, group) in enumerate(zip(rows, groups, strict=True)):
        for k, j in enumerate(group):
            following[:, i * n : (i + 1) * n] += SP[:, j * n : (j + 1) * n] @ row[:, k * n : (k + 1) * n].T
        gain, sigma = gains_L[i], noise.measurement[i]
        following[i * n : (i + 1) * n, i * n : (i + 1) * n] += gain @ sigma @ gain.T
    return (following + following.T) / 2


def _gains(problem: Problem, rows: list[Matrix], gains_L: list[Matrix], groups: list[list[int]]) -> Gains:
    """The observer's gains for S's rows: W uniform on each in-neighbourhood, M_ij = S_ij − ϖ_ij A."""
    n, A = problem.n_states, problem.A
    W = consensus_weights(problem, "uniform")
    position = {(i, j): k for i, group in enumerate(groups) for k, j in enumerate(group)}
    M = []
    for j, i in problem.edges:
        block = rows[i][:, position[i, j] * n : (position[i, j] + 1) * n]
        M.append(block - W[i, j] * A)
    return Gains(W=W, L=tuple(gains_L), M=tuple(M))
