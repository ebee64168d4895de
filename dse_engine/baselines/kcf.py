"""The Kalman consensus filter of Olfati-Saber (CDC 2009, Algorithm 1), in error coordinates.

Node i keeps a prior x̄_i and its covariance P_i. Each step it broadcasts
(u_i, U_i, x̄_i) with u_i = C_iᵀ Σ_i⁻¹ y_i and U_i = C_iᵀ Σ_i⁻¹ C_i, fuses what
arrived over J_i = {i} ∪ N_i, and updates

    M_i   = (P_i⁻¹ + S_i)⁻¹,                 S_i = Σ_{j∈J_i} U_j,  z_i = Σ_{j∈J_i} u_j
    x̂_i   = x̄_i + M_i (z_i − S_i x̄_i) + γ_i M_i Σ_{j∈N_i} (x̄_j − x̄_i),   γ_i = ε / (1 + ‖M_i‖_F)
    P_i  ← A M_i Aᵀ + Σ_w,                  x̄_i ← A x̂_i.

The gains M_i, γ_i depend on the covariances only, never on the data, so with
ē_i = x − x̄_i the filter is simulated exactly without the plant state:

    x − x̂_i = ē_i − M_i (S_i ē_i + Σ_{j∈J_i} C_jᵀ Σ_j⁻¹ v_j) + γ_i M_i Σ_{j∈N_i} (ē_j − ē_i),
    ē_i(t+1) = A (x − x̂_i) + w.

The gains are recomputed every step (the filter is time-varying, not replaced by
a steady state). A lost message j → i carries neither u_j, U_j nor x̄_j: node i
fuses without it and uses x̄_i in place of x̄_j in the consensus term, which then
vanishes for that edge. Without loss the covariances are the same in every run
and are propagated once; with loss each run has its own.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import block_diag

from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

# P_i past this means the node's own Riccati recursion has no bound (its neighbourhood cannot detect
# a mode of A); soon after, ‖M_i‖_F² overflows and every number is lost.
COVARIANCE_LIMIT = 1e100


def default_consensus_gain(problem: Problem) -> float:
    """ε = 1/(1 + Δ), Δ the largest in-degree.

    ‖γ_i M_i‖₂ < ε, so the consensus step is a Perron-matrix step I − εL with
    ε < 1/Δ (Olfati-Saber, Fax and Murray 2007): it averages and cannot overshoot.
    """
    degrees = np.bincount([target for _, target in problem.edges], minlength=problem.n_nodes)
    return 1.0 / (1.0 + float(degrees.max(initial=0)))


class KalmanConsensus:
    def __init__(self, problem: Problem, noise: Noise, consensus_gain: float, runs: int, lossy: bool):
        n, N = problem.n_states, problem.n_nodes
        self.A, self.At, self.process = problem.A, problem.A.T.copy(), noise.process
        self.eps, self.n, self.N = consensus_gain, n, N
        weights = [c.T @ np.linalg.inv(sigma) for c, sigma in zip(problem.C, noise.measurement, strict=True)]
        self.U = np.stack([w @ c for w, c in zip(weights, problem.C, strict=True)])  # (N, n, n)
        self.info_t = block_diag(*weights).T  # v (…, p) → col(C_iᵀ Σ_i⁻¹ v_i) (…, N·n)
        self.sources = np.array([s for s, _ in problem.edges], dtype=int)
        self.targets = np.array([t for _, t in problem.edges], dtype=int)
        self.incidence = np.zeros((N, len(problem.edges)))
        self.incidence[self.targets, np.arange(len(problem.edges))] = 1.0
        self.covariance_runs = runs if lossy else 1
        self.step = 0
        self.unbounded_at: int | None = None  # the step at which some P_i passed COVARIANCE_LIMIT
        self.unbounded_nodes: list[int] = []

    def initial_covariance(self) -> Matrix:
        """P_i(0) = I: the covariance of x(0) ~ N(0, I) about the initial estimate 0."""
        return np.broadcast_to(np.eye(self.n), (self.covariance_runs, self.N, self.n, self.n)).copy()

    def advance(self, state, length, w, v, lost):
        e, P = state
        runs = e.shape[0]
        squared = np.empty((length, runs, self.N))
        info = None if v is None else (v @ self.info_t).reshape(length, runs, self.N, self.n)
        identity = np.eye(self.n)
        E = self.sources.size
        for k in range(length):
            delivered = np.ones((1, E)) if lost is None else 1.0 - lost[k]
            fuse = delivered[:, None, :] * self.incidence  # (runs or 1, N, E): 1 where j → i arrived
            S = self.U + (fuse @ self.U[self.sources].reshape(E, self.n * self.n)).reshape(-1, self.N, self.n, self.n)
            M = np.linalg.solve(identity + P @ S, P)  # (P⁻¹ + S)⁻¹ = (I + P S)⁻¹ P, also for singular P
            M = (M + np.swapaxes(M, -1, -2)) / 2
            gamma = self.eps / (1.0 + np.sqrt((M * M).sum(axis=(-1, -2))))
            innovation = (S @ e[..., None])[..., 0]
            if info is not None:
                innovation = innovation + info[k] + fuse @ info[k][:, self.sources]
            consensus = fuse @ (e[:, self.sources] - e[:, self.targets])
            correction = gamma[..., None] * consensus - innovation
            posterior = e + (M @ correction[..., None])[..., 0]
            e = posterior @ self.At
            if w is not None:
                e = e + w[k][:, None, :]
            P = self.A @ M @ self.At + self.process
            squared[k] = np.einsum("rnk,rnk->rn", e, e)
            self.step += 1
            size = np.abs(P).max(axis=(0, 2, 3))
            if not np.all(size < COVARIANCE_LIMIT):  # also NaN
                self.unbounded_at = self.step
                self.unbounded_nodes = [int(i) for i in np.flatnonzero(~(size < COVARIANCE_LIMIT))]
                squared[k:] = np.inf  # the statistics stop here
                break
        return (e, P), squared
