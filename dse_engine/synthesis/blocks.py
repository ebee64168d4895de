"""The block variables of every block-diagonal program: Q_i, G_i = Q_iL_i, H_ij = Q_iZ_ij, QS, and the gains.

S depends on W and M only through Z_ij = ϖ_ij A + M_ij: S_ij = Z_ij for an edge j → i and
S_ii = A + L_i C_i − Σ_j Z_ij (because ϖ_ii = 1 − Σ_j ϖ_ij). With Q = diag(Q_1, …, Q_N) the products
G_i = Q_iL_i and H_ij = Q_iZ_ij are free variables and QS is linear in (Q_i, G_i, H_ij), so Theorem 1's
NMI becomes an LMI (:mod:`dse_engine.synthesis.block_program`). Its solution is also a complementary
point (P = Q⁻¹ exactly) of Algorithm 1's feasible set, so it serves as a start. Gains are recovered
as L_i = Q_i⁻¹G_i and M_ij = Q_i⁻¹H_ij with W = I: all neighbour coupling is carried by M.

Coordinates: S is linear in (A, L, M) with W = I, so S/s is the error matrix of A/s, and a per-node
change of coordinates e_i → T_i e_i maps S to T S T⁻¹ without leaving the structure (S_ij for j ≠ i
stays free). The variables can be those of S̃ = T S T⁻¹/s with Q = Tᵀ Q̃ T: s = ρ(A) puts the plant's
fastest mode at 1 (the paper's A has an eigenvalue of 10); T_i = Q_i^{1/2} from an earlier solution
makes the wanted Q̃ close to I where Q itself needs a condition number like |λ|^{2(N−1)} (a fast mode
seen by one node of a ring). Without scalings T = I and s = 1: the variables are Q_i, G_i, H_ij.

Lost messages (options.link_loss, probability p_k on edge k = j → i): a lost message makes node i use x̂_i
for x̂_j, which changes S by G_k (K_ij added to block (i, i), subtracted from block (i, j)). Q G_k lives in
block row i only: R_k = Q_iK_ij (e_i − e_j)ᵀ ⊗ I, linear in the variables like QS; so is Q S̄ with the mean
S̄ = S + Σ_k p_k G_k (:meth:`BlockVariables.QS_mean`; the edge term of R_k is :meth:`BlockVariables.edge_term`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cvxpy as cp
import numpy as np
import scipy.sparse
from scipy.linalg import block_diag

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.solver import Iterate


def assemble(
    problem: Problem, diagonal: Callable[[int], cp.Expression], edge: Callable[[int], cp.Expression]
) -> cp.Expression:
    """The N×N block matrix shaped like S: ``diagonal(i)`` at (i, i), ``edge(k)`` at (i, j) for edge k = j → i,
    zero blocks elsewhere."""
    n, N = problem.n_states, problem.n_nodes
    zero = np.zeros((n, n))
    edge_of = problem.edge_of_block
    return cp.bmat(
        [
            [diagonal(i) if i == j else edge(edge_of[(i, j)]) if (i, j) in edge_of else zero for j in range(N)]
            for i in range(N)
        ]
    )


class BlockVariables:
    """Q̃_i, G̃_i, H̃_ij of one problem in the coordinates Q = TᵀQ̃T, S = sT⁻¹S̃T (module docstring).

    ``scalings``: the T_i (None: T = I); ``plant_scaled``: s = max(1, ρ(A)) rather than 1.
    """

    def __init__(self, problem: Problem, scalings: list[Matrix] | None = None, plant_scaled: bool = False):
        self.problem = problem
        n, N = problem.n_states, problem.n_nodes
        self.scale = max(1.0, float(np.max(np.abs(np.linalg.eigvals(problem.A))))) if plant_scaled else 1.0
        self.T = scalings
        self.T_inv = [np.linalg.inv(t) for t in scalings] if scalings is not None else None
        self.Q_blocks = [cp.Variable((n, n), symmetric=True, name=f"Q_{i}") for i in range(N)]
        self.G = [cp.Variable((n, c.shape[0]), name=f"G_{i}") if c.shape[0] else None for i, c in enumerate(problem.C)]
        self.H = [cp.Variable((n, n), name=f"H_{t}_{s}") for s, t in problem.edges]

    def Q(self) -> cp.Expression:
        n, N = self.problem.n_states, self.problem.n_nodes
        return cp.bmat([[self.Q_blocks[i] if i == j else np.zeros((n, n)) for j in range(N)] for i in range(N)])

    def coupling(self, i: int) -> cp.Expression:
        """(Q̃S̃)_ii = Q̃_iÃ_i + G̃_iC̃_i − Σ_j H̃_ij T_jT_i⁻¹, with Ã_i = T_iAT_i⁻¹/s and C̃_i = C_iT_i⁻¹."""
        problem, T, T_inv = self.problem, self.T, self.T_inv
        A = problem.A if T is None else T[i] @ problem.A @ T_inv[i]
        block = self.Q_blocks[i] @ (A / self.scale)
        if self.G[i] is not None:
            block = block + self.G[i] @ (problem.C[i] if T is None else problem.C[i] @ T_inv[i])
        for k in problem.in_edges[i]:
            source = problem.edges[k][0]
            block = block - (self.H[k] if T is None else self.H[k] @ (T[source] @ T_inv[i]))
        return block

    def edge_term(self, k: int) -> cp.Expression:
        """Q̃_iK̃_ij T̃ for edge k = j → i in block (i, i): H̃_ij T_jT_i⁻¹ (H̃_ij unscaled), what a lost message adds."""
        source, target = self.problem.edges[k]
        H = self.H[k]
        return H if self.T is None else H @ (self.T[source] @ self.T_inv[target])

    def QS_mean(self, loss: np.ndarray) -> cp.Expression:
        """Q̃S̄̃ with S̄ = S + Σ_k p_k G_k: (i, i) gains Σ_j p_ij·(edge term), (i, j) is (1 − p_ij)·H̃_ij."""
        problem = self.problem

        def diagonal(i: int) -> cp.Expression:
            block = self.coupling(i)
            for k in problem.in_edges[i]:
                if loss[k] > 0:
                    block = block + loss[k] * self.edge_term(k)
            return block

        return assemble(problem, diagonal, lambda k: (1 - loss[k]) * self.H[k])

    def spread_rows(self, edges: Sequence[int], weights: Sequence[float]) -> cp.Expression:
        """The rows w_k·R_k of a lossy LMI, one block row of n per edge k = j → i of ``edges``: R_k = Q̃_iK̃_ij
        (e_i − e_j)ᵀ ⊗ I, the edge term in column i and −H̃_ij in column j. The blocks are placed by sparse
        selectors (a grid of mostly zero blocks costs seconds to compile on a 40-node ring)."""
        m, N = len(edges), self.problem.n_nodes
        rows = []
        for a, (k, weight) in enumerate(zip(edges, weights, strict=True)):
            source, target = self.problem.edges[k]
            place = self._selector(m, a)
            rows.append(place @ (weight * self.edge_term(k)) @ self._selector(N, target).T)
            rows.append(place @ (-weight * self.H[k]) @ self._selector(N, source).T)
        return sum(rows)

    def spread_diagonal(self, diagonal: Sequence[cp.Expression]) -> cp.Expression:
        """blkdiag(diagonal) of n×n blocks, placed by sparse selectors, for the block rows of :meth:`spread_rows`."""
        m = len(diagonal)
        return sum(self._selector(m, a) @ block @ self._selector(m, a).T for a, block in enumerate(diagonal))

    def _selector(self, count: int, index: int) -> scipy.sparse.csr_array:
        """(count·n) × n, block ``index`` of ``count`` the identity."""
        unit = scipy.sparse.coo_array(([1.0], ([index], [0])), shape=(count, 1))
        return scipy.sparse.csr_array(scipy.sparse.kron(unit, np.eye(self.problem.n_states)))

    def QS(self) -> cp.Expression:
        """Q̃S̃, linear in (Q̃_i, G̃_i, H̃_ij): (Q̃S̃)_ii as :meth:`coupling` and (Q̃S̃)_ij = H̃_ij for an edge j → i."""
        return assemble(self.problem, self.coupling, lambda k: self.H[k])

    def offset(self, i: int | None = None) -> Matrix:
        """T⁻ᵀT⁻¹ (I without scalings), or its block i: Q̃ − s²S̃ᵀQ̃S̃ ⪰ T⁻ᵀT⁻¹ is Q − SᵀQS ⪰ I here."""
        if i is not None:
            return np.eye(self.problem.n_states) if self.T_inv is None else self.T_inv[i].T @ self.T_inv[i]
        if self.T_inv is None:
            return np.eye(self.problem.stacked_states)
        T_inv = block_diag(*self.T_inv)
        return T_inv.T @ T_inv

    def condition(self) -> float:
        """The largest condition number of a solved Q̃_i: when large, these coordinates are worn out."""
        return max(float(np.linalg.cond(block.value)) for block in self.Q_blocks)

    def iterate(self) -> Iterate:
        """Q = diag(T_iᵀQ̃_iT_i), P = Q⁻¹ and the gains L_i = sT_i⁻¹Q̃_i⁻¹G̃_i, M_ij = sT_i⁻¹Q̃_i⁻¹H̃_ijT_j, W = I."""
        problem, T, T_inv, s = self.problem, self.T, self.T_inv, self.scale
        n = problem.n_states
        scaled = [(block.value + block.value.T) / 2 for block in self.Q_blocks]
        blocks = scaled if T is None else [(b + b.T) / 2 for b in (T[i].T @ scaled[i] @ T[i] for i in range(len(T)))]

        def back(i: int, X: Matrix) -> Matrix:  # s T_i⁻¹ Q̃_i⁻¹ X
            solved = np.linalg.solve(scaled[i], X)
            return s * solved if T is None else s * T_inv[i] @ solved

        L = tuple(back(i, g.value) if g is not None else np.zeros((n, 0)) for i, g in enumerate(self.G))
        M = tuple(
            back(t, h.value) if T is None else back(t, h.value) @ T[j]
            for (j, t), h in zip(problem.edges, self.H, strict=True)
        )
        return Iterate(
            Q=block_diag(*blocks),
            P=block_diag(*(np.linalg.inv(block) for block in blocks)),
            gains=Gains(W=np.eye(problem.n_nodes), L=L, M=M),
        )
