"""The semidefinite programs of Algorithm 1, eq. (iter_opt)–(iter_LMI).

Decision variables: Q, P (symmetric, N·n×N·n), the weights ϖ_ij of W on the
graph's support, L_i (n×p_i) and M_ij (n×n) per edge j → i. Constraints:

    [[−Q, Sᵀ], [S, −P]] ⪯ −margin·I,   S = W⊗A + LC − M̄,
    [[Q, I], [I, P]] ⪰ 0,   Q ⪰ margin·I,   W 1 = 1.

The start (pure feasibility) and every linearized step 𝒫_k (minimise
Tr(Q_k P) + Tr(P_k Q)) share the constraint expressions. Each step is a new
cvxpy problem with Q_k, P_k as constants: compiling Q_k, P_k as DPP Parameters
instead was measured slower (about 4.4 s against 3.1 s per step on the paper's
G_b) and used a third more memory, because the parametrised objective carries a
dense parameter tensor.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.blocks import assemble
from dse_engine.synthesis.solver import Iterate, SolveReport, solve


class CCLProgram:
    """The constraints of one problem, built once; each step adds its objective."""

    def __init__(self, problem: Problem):
        self.problem = problem
        n, N = problem.n_states, problem.n_nodes
        size = N * n
        margin = problem.options.margin
        self.Q = cp.Variable((size, size), symmetric=True, name="Q")
        self.P = cp.Variable((size, size), symmetric=True, name="P")
        self.weights = {(i, i): cp.Variable(name=f"w_{i}_{i}") for i in range(N)}
        for source, target in problem.edges:
            self.weights[(target, source)] = cp.Variable(name=f"w_{target}_{source}")
        self.L = [cp.Variable((n, c.shape[0]), name=f"L_{i}") if c.shape[0] else None for i, c in enumerate(problem.C)]
        self.M = [cp.Variable((n, n), name=f"M_{t}_{s}") for s, t in problem.edges]
        self.S = self._error_matrix()

        identity = np.eye(size)
        constraints = [
            cp.bmat([[-self.Q, self.S.T], [self.S, -self.P]]) << -margin * np.eye(2 * size),
            cp.bmat([[self.Q, identity], [identity, self.P]]) >> 0,
            self.Q >> margin * identity,
        ]
        constraints += [sum(self.weights[(i, j)] for j in (i, *problem.in_neighbours[i])) == 1 for i in range(N)]
        self._constraints = constraints
        self._start = cp.Problem(cp.Minimize(0), constraints)

    def _error_matrix(self) -> cp.Expression:
        """S block by block: S_ii = ϖ_ii A + L_i C_i − Σ_j M_ij, S_ij = ϖ_ij A + M_ij (edge j → i)."""
        problem = self.problem
        A, edges = problem.A, problem.edges

        def diagonal(i: int) -> cp.Expression:
            block = self.weights[(i, i)] * A
            if self.L[i] is not None:
                block = block + self.L[i] @ problem.C[i]
            for k in problem.in_edges[i]:
                block = block - self.M[k]
            return block

        def edge(k: int) -> cp.Expression:
            source, target = edges[k]
            return self.weights[(target, source)] * A + self.M[k]

        return assemble(problem, diagonal, edge)

    def solve_start(self) -> SolveReport:
        """The LMI feasibility problem that gives Q_0, P_0 (Algorithm 1, line 2)."""
        return solve(self._start)

    def solve_step(self, Q_k: Matrix, P_k: Matrix) -> SolveReport:
        """𝒫_k: minimise Tr(Q_k P) + Tr(P_k Q) over the same constraints."""
        objective = cp.trace(((Q_k + Q_k.T) / 2) @ self.P) + cp.trace(((P_k + P_k.T) / 2) @ self.Q)
        return solve(cp.Problem(cp.Minimize(objective), self._constraints))

    def iterate(self) -> Iterate:
        """Q, P and the gains of the last usable solve."""
        return Iterate(Q=self.Q.value, P=self.P.value, gains=self.gains())

    def gains(self) -> Gains:
        """The gains of the last usable solve, with each W row made to sum to 1 exactly.

        The solver meets W 1 = 1 only to its tolerance; ϖ_ii absorbs the rest so
        that the stored gains satisfy the constraint in floating point.
        """
        problem = self.problem
        N, n = problem.n_nodes, problem.n_states
        W = np.zeros((N, N))
        for (i, j), weight in self.weights.items():
            if i != j:
                W[i, j] = float(weight.value)
        W[np.diag_indices(N)] = 1.0 - W.sum(axis=1)
        L = tuple(np.array(gain.value, dtype=float) if gain is not None else np.zeros((n, 0)) for gain in self.L)
        M = tuple(np.array(gain.value, dtype=float) for gain in self.M)
        return Gains(W=W, L=L, M=M)
