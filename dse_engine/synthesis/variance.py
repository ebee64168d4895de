"""The min-variance program: the smallest certified steady-state MSE with a block-diagonal Q.

With noise covariance V = (1⊗I)Σ_w(1⊗I)ᵀ + blkdiag(L_iΣ_iL_iᵀ) and Q − SᵀQS ⪰ I,
tr Σ_e ≤ tr(VQ) = Σ_i tr(Σ_w Q_i) + Σ_i tr(Σ_i L_iᵀQ_iL_i) (derivation in
:mod:`dse_engine.checks.performance`). With G_i = Q_iL_i the last terms are
tr(Σ_i^{1/2} G_iᵀQ_i⁻¹G_i Σ_i^{1/2}), bounded by tr Y_i through the Schur complement
[[Y_i, Σ_i^{1/2}G_iᵀ], [G_iΣ_i^{1/2}, Q_i]] ⪰ 0, so the program is an SDP:

    minimise Σ_i tr(Σ_w Q_i) + tr Y_i
    s.t. [[Q − I, (QS)ᵀ/r], [QS/r, Q]] ⪰ 0 and the Schur blocks above,

where r = options.rate when a rate is required (then SᵀQS ⪯ r²(Q − I) ⪯ r²Q
and Q − SᵀQS ⪰ (1 − r²)Q + r²I ⪰ I), else r = 1.

It is posed in the scaled coordinates of :class:`dse_engine.synthesis.rate.ScaledBlocks`
(Q = TᵀQ̃T, S = sT⁻¹S̃T, L_i = sT_i⁻¹L̃_i), where the constraints read
Q̃ − s²S̃ᵀQ̃S̃ ⪰ T⁻ᵀT⁻¹, tr(Σ_wQ_i) = tr(T_iΣ_wT_iᵀQ̃_i) and L_iᵀQ_iL_i = s²G̃_iᵀQ̃_i⁻¹G̃_i.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
from scipy.linalg import block_diag, sqrtm

from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.rate import ScaledBlocks
from dse_engine.synthesis.sdp import Iterate, SolveReport, solve


def _root(sigma: Matrix) -> Matrix:
    root = np.real(sqrtm((sigma + sigma.T) / 2)) if sigma.size else sigma
    return (root + root.T) / 2


def variance_cost(
    problem: Problem,
    Q_blocks: list[cp.Variable],
    G: list[cp.Variable | None],
    T: list[Matrix] | None = None,
    scale: float = 1.0,
) -> tuple[cp.Expression, list[cp.Constraint]]:
    """Σ_i tr(Σ_w Q_i) + tr Y_i and the Schur blocks that make tr Y_i ≥ tr(Σ_i^{1/2}L_iᵀQ_iL_iΣ_i^{1/2}).

    ``Q_blocks`` and ``G`` are the variables Q̃_i and G̃_i of the coordinates Q_i = T_iᵀQ̃_iT_i,
    L_i = scale·T_i⁻¹Q̃_i⁻¹G̃_i (T_i = I and scale 1: the variables themselves).
    """
    noise = problem.noise
    T = T or [np.eye(problem.n_states)] * problem.n_nodes
    cost = sum(cp.trace((T_i @ noise.process @ T_i.T) @ q) for T_i, q in zip(T, Q_blocks, strict=True))
    schur = []
    for i, (q, g) in enumerate(zip(Q_blocks, G, strict=True)):
        if g is None or not np.any(noise.measurement[i]):
            continue
        root = _root(noise.measurement[i])
        Y = cp.Variable(root.shape, symmetric=True, name=f"Y_{i}")
        coupling = scale * g @ root
        schur.append(cp.bmat([[Y, coupling.T], [coupling, q]]) >> 0)
        cost = cost + cp.trace(Y)
    return cost, schur


class VarianceProgram:
    def __init__(self, problem: Problem, scalings: list[Matrix] | None = None, rate: float | None = None):
        self.problem = problem
        blocks = self.blocks = ScaledBlocks(problem, scalings)
        s = blocks.scale
        Q, QS = blocks.Q(), blocks.QS()
        T_inv = block_diag(*blocks.T_inv)
        # With a required rate r, (S/r)ᵀQ(S/r) ⪯ Q − I gives both SᵀQS ⪯ r²Q and Q − SᵀQS ⪰ I (as Q ⪰ I):
        # one LMI where two sharing Q left Clarabel without an interior to follow.
        factor = s / (rate if rate is not None else 1.0)
        constraints = [cp.bmat([[Q - T_inv.T @ T_inv, factor * QS.T], [factor * QS, Q]]) >> 0]
        cost, schur = variance_cost(problem, blocks.Q_blocks, blocks.G, blocks.T, s)
        self._program = cp.Problem(cp.Minimize(cost), constraints + schur)

    def solve(self, solver: str = "CLARABEL") -> SolveReport:
        return solve(self._program, solver)

    def iterate(self) -> Iterate:
        return self.blocks.iterate()
