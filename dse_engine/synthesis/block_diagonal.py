"""The block-diagonal design: Theorem 1 with Q = diag(Q_1, …, Q_N), as one SDP.

S depends on W and M only through Z_ij = ϖ_ij A + M_ij: S_ij = Z_ij for an edge
j → i and S_ii = A + L_i C_i − Σ_j Z_ij (because ϖ_ii = 1 − Σ_j ϖ_ij). With a
block-diagonal Q the products G_i = Q_i L_i and H_ij = Q_i Z_ij are free
variables, QS is linear in (Q_i, G_i, H_ij), and the NMI (nonlinearMI) becomes
the LMI

    [[Q, (QS)ᵀ], [QS, Q]] ⪰ margin·I,   Q_i ⪰ I,

solved once (minimising Σ tr Q_i keeps Q well conditioned; the scale of Q is
free, so Q_i ⪰ I loses nothing). Every block stays n×n and the LMI keeps the
sparsity of the graph, so this scales to networks where the full-Q iteration
does not; the price is conservatism: it asks for a Lyapunov function that is a
sum of per-node terms Σ e_iᵀ Q_i e_i. Its solution is also a complementary
point (P = Q⁻¹ exactly) of Algorithm 1's feasible set, so it serves as a start.

Gains are recovered as L_i = Q_i⁻¹ G_i and M_ij = Q_i⁻¹ H_ij with W = I: all
neighbour coupling is carried by M.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
from scipy.linalg import block_diag

from dse_engine.model.gains import Gains
from dse_engine.model.problem import Problem
from dse_engine.synthesis.sdp import Iterate, SolveReport, solve


class BlockDiagonalProgram:
    def __init__(self, problem: Problem):
        self.problem = problem
        A, n, N = problem.A, problem.n_states, problem.n_nodes
        margin = problem.options.margin
        self.Q_blocks = [cp.Variable((n, n), symmetric=True, name=f"Q_{i}") for i in range(N)]
        self.G = [cp.Variable((n, c.shape[0]), name=f"G_{i}") if c.shape[0] else None for i, c in enumerate(problem.C)]
        self.H = [cp.Variable((n, n), name=f"H_{t}_{s}") for s, t in problem.edges]
        edge_index = {(t, s): k for k, (s, t) in enumerate(problem.edges)}
        zero = np.zeros((n, n))
        rows, q_rows = [], []
        for i in range(N):
            row = []
            for j in range(N):
                if i == j:
                    block = self.Q_blocks[i] @ A
                    if self.G[i] is not None:
                        block = block + self.G[i] @ problem.C[i]
                    for q in problem.in_neighbours[i]:
                        block = block - self.H[edge_index[(i, q)]]
                elif (i, j) in edge_index:
                    block = self.H[edge_index[(i, j)]]
                else:
                    block = zero
                row.append(block)
            rows.append(row)
            q_rows.append([self.Q_blocks[i] if i == j else zero for j in range(N)])
        QS = cp.bmat(rows)
        Q = cp.bmat(q_rows)
        constraints = [cp.bmat([[Q, QS.T], [QS, Q]]) >> margin * np.eye(2 * N * n)]
        constraints += [block >> np.eye(n) for block in self.Q_blocks]
        objective = cp.Minimize(sum(cp.trace(block) for block in self.Q_blocks))
        self._program = cp.Problem(objective, constraints)

    def solve(self) -> SolveReport:
        return solve(self._program)

    def iterate(self) -> Iterate:
        """Q = diag(Q_i), P = Q⁻¹ and the recovered gains of the last usable solve."""
        return recover_iterate(self.problem, self.Q_blocks, self.G, self.H)


def recover_iterate(
    problem: Problem, Q_blocks: list[cp.Variable], G: list[cp.Variable | None], H: list[cp.Variable]
) -> Iterate:
    """Q = diag(Q_i), P = Q⁻¹ and L_i = Q_i⁻¹G_i, M_ij = Q_i⁻¹H_ij with W = I, from solved variables."""
    n = problem.n_states
    blocks = [(block.value + block.value.T) / 2 for block in Q_blocks]
    L = tuple(
        np.linalg.solve(blocks[i], G[i].value) if G[i] is not None else np.zeros((n, 0)) for i in range(problem.n_nodes)
    )
    M = tuple(np.linalg.solve(blocks[t], gain.value) for (_, t), gain in zip(problem.edges, H, strict=True))
    Q = block_diag(*blocks)
    P = block_diag(*(np.linalg.inv(block) for block in blocks))
    return Iterate(Q=Q, P=P, gains=Gains(W=np.eye(problem.n_nodes), L=L, M=M))
