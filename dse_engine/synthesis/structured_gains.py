"""The structured gains as one vector θ = (vec L_1, …, vec L_N, vec M_1, …, vec M_E), W held fixed.

The local searches over the gains (:mod:`dse_engine.synthesis.polish` on ρ(S),
:mod:`dse_engine.synthesis.variance_descent` on the exact MSE) move exactly the free entries of
S = W⊗A + LC − M̄: S_ii = ϖ_iiA + L_iC_i − Σ_j M_ij and S_ij = ϖ_ijA + M_ij for an edge j → i. A
gradient on S, G with df = ⟨G, dS⟩, therefore pulls back to θ as ∂f/∂L_i = G_iiC_iᵀ and
∂f/∂M_ij = G_ij − G_ii.
"""

from __future__ import annotations

import numpy as np

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem


class StructuredGains:
    """The map between gains (with ``W`` fixed) and θ, and the pull-back of gradients on S to θ."""

    def __init__(self, problem: Problem, W: Matrix):
        self.problem = problem
        self.W = W
        n = problem.n_states
        self.shapes = [(n, c.shape[0]) for c in problem.C] + [(n, n)] * len(problem.edges)
        self.base = np.kron(W, problem.A)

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

    def error_matrix(self, gains: Gains) -> Matrix:
        """S = W⊗A + LC − M̄ as :func:`dse_engine.model.gains.error_matrix` gives it, assembled block by block:
        a search builds it at every step, and this is several times faster."""
        problem, n = self.problem, self.problem.n_states
        S = self.base.copy()
        for i, (gain, c) in enumerate(zip(gains.L, problem.C, strict=True)):
            S[i * n : (i + 1) * n, i * n : (i + 1) * n] += gain @ c
        for (j, i), gain in zip(problem.edges, gains.M, strict=True):
            S[i * n : (i + 1) * n, j * n : (j + 1) * n] += gain
            S[i * n : (i + 1) * n, i * n : (i + 1) * n] -= gain
        return S

    def pull_back(self, G: Matrix) -> np.ndarray:
        """∂f/∂θ from G = ∂f/∂S (df = ⟨G, dS⟩, the Frobenius product)."""
        problem, n = self.problem, self.problem.n_states

        def block(i: int, j: int) -> Matrix:
            return G[i * n : (i + 1) * n, j * n : (j + 1) * n]

        grads = [block(i, i) @ c.T for i, c in enumerate(problem.C)]
        grads += [block(i, j) - block(i, i) for j, i in problem.edges]  # edge j → i: S_ij += M, S_ii −= M
        return np.concatenate([g.ravel() for g in grads])
