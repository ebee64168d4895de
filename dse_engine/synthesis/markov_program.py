"""The mode-coupled program for bursty loss: gains whose Markov jump error system is mean-square stable.

With bursty options.link_loss the error is the Markov jump linear system of :mod:`dse_engine.checks.markov_loss`:
in loss mode m (the 0/1 states of the K bursty edges) e(t+1) = A_m e(t), the memoryless edges averaged, so that
E[A_mᵀ X A_m] = S̄_mᵀXS̄_m + Σ_k c_k G_kᵀXG_k over them (c_k = p_k(1 − p_k), S̄_m = S + Σ_k ℓ_k(m) G_k). The
adjoint of that module's second-moment map 𝓛 is 𝓛*(P)_m = E[A_mᵀ 𝓔_m(P) A_m] with 𝓔_m(P) = Σ_{m'} Pr(m → m')
P_{m'}: V(e, m) = eᵀP_m e has E[V(t+1) | e(t), θ(t) = m] = e(t)ᵀ𝓛*(P)_m e(t). So the errors are mean-square
stable (ρ(𝓛) = ρ(𝓛*) < 1) iff some P_m ≻ 0 have P_m − 𝓛*(P)_m ≻ 0 for every m (Costa, Fragoso and Marques,
Discrete-Time Markov Jump Linear Systems, 2005, ch. 3).

The gains enter A_m, and P_m − 𝓛*(P)_m is bilinear in (P, gains). With the block variables of
:mod:`dse_engine.synthesis.blocks` (Q = diag(Q_i), G_i = Q_iL_i, H_ij = Q_iZ_ij, shared by every mode) QS̄_m is
linear, and S̄_mᵀ𝓔_mS̄_m = (QS̄_m)ᵀ(Q𝓔_m⁻¹Q)⁻¹(QS̄_m). For 𝓔 ≻ 0, (Q − 𝓔)𝓔⁻¹(Q − 𝓔) ⪰ 0 gives
2Q − 𝓔 ⪯ Q𝓔⁻¹Q (de Oliveira, Bernussou and Geromel, 1999), so where 2Q − 𝓔_m ≻ 0,
(2Q − 𝓔_m)⁻¹ ⪰ Q⁻¹𝓔_mQ⁻¹ and the Schur complement of

    [[P_m, (QS̄_m)ᵀ, √c_k R_kᵀ, …], [QS̄_m, 2Q − 𝓔_m, 0, …], [√c_k R_k, 0, 2Q_{i(k)} − 𝓔_m^{i(k)i(k)}], …] ≻ 0

bounds P_m − 𝓛*(P)_m ≻ 0 from inside: an LMI in (P_m, Q_i, G_i, H_ij), one per mode, with one n×n block per
memoryless lossy edge k = j → i. That block: R_k = QG_k lives in block row i (:mod:`dse_engine.synthesis.blocks`),
so G_kᵀ𝓔G_k = R_kᵀQ_i⁻¹𝓔^{ii}Q_i⁻¹R_k needs only the block (i, i) of 𝓔_m, and 2Q_i − 𝓔^{ii} ⪯ Q_i(𝓔^{ii})⁻¹Q_i
as above. A solution's gains L_i = Q_i⁻¹G_i, M_ij = Q_i⁻¹H_ij are mean-square stable under the Markov model; the
P_m are full (only the gains need the block-diagonal Q), coupled through the transition probabilities. Every
P_m ≻ 0 follows from its LMI's first block, and 𝓔_m ≻ 0 with it.

A design must verify without loss too (ρ(S) < 1; the lossy programs add the same Q's lossless decrease): one more
LMI [[P₀, (QS)ᵀ], [QS, 2Q − P₀]] ≻ 0 with its own full P₀ gives SᵀP₀S ≺ P₀, and P₀ is the returned point's Q,
a Lyapunov matrix of S (the certificate's, lyapunov "full").

The program is homogeneous in its variables, so it maximises the common margin t of all its LMIs with Q_i ⪯ I
(which bounds 𝓔_m ≺ 2I and so t): t > 0 is a solution, and the program is well posed for any chains (no
infeasible status near the boundary, as the margin program of :mod:`dse_engine.synthesis.block_program`). It is
a sufficient condition (a shared block-diagonal Q, the slack bound): the exact test of :mod:`dse_engine.checks.
markov_loss` on the recovered gains is what accepts them. Unscaled coordinates (T = I, s = 1).

Size: 2^K LMIs of side 2·N·n_x + (memoryless lossy edges)·n_x and 2^K + 1 full P of N·n_x, every P_m in every
mode LMI the transitions reach, so the solver's KKT system is dense in them and the cost grows fast with K: the
plan builds it up to :data:`~dse_engine.synthesis.ladder.MARKOV_MAX_MODE_EDGES` bursty edges and
:data:`~dse_engine.synthesis.ladder.MARKOV_MAX_ENTRIES` entries of those LMIs, and skips it beyond with the reason.
"""

from __future__ import annotations

from itertools import product

import cvxpy as cp
import numpy as np

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.blocks import BlockVariables
from dse_engine.synthesis.solver import Iterate, SolveReport, solve


class MarkovProgram:
    """The mode-coupled program of one problem with bursty options.link_loss (module docstring)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        chains = problem.link_chains
        self.blocks = blocks = BlockVariables(problem)
        mode_edges = np.flatnonzero(chains.bursty)
        K, d = len(mode_edges), problem.stacked_states
        averaged = chains.mean_loss.copy()
        averaged[mode_edges] = 0.0  # the bursty edges' states enter the mode means, not the spread
        self.memoryless = [int(k) for k in np.flatnonzero(averaged > 0)]
        self.spread = [np.sqrt(averaged[k] * (1 - averaged[k])) for k in self.memoryless]
        losses = np.tile(averaged, (2**K, 1))
        losses[:, mode_edges] = np.array(list(product((0.0, 1.0), repeat=K))).reshape(2**K, K)
        transition = np.ones((1, 1))
        for P in chains.transitions()[mode_edges]:
            transition = np.kron(transition, P)  # Pr(m → m'), the modes' digits in C order as in markov_loss
        self.modes = 2**K
        self.P = [cp.Variable((d, d), symmetric=True, name=f"P_{m}") for m in range(2**K)]
        self.nominal = cp.Variable((d, d), symmetric=True, name="P_nominal")
        self.t = cp.Variable(name="margin_t")
        lmis = [self._mode_lmi(self.P[m], self._expected(transition[m]), losses[m]) for m in range(2**K)]
        Q, QS = blocks.Q(), blocks.QS()
        nominal = cp.bmat([[self.nominal, QS.T], [QS, 2 * Q - self.nominal]])
        constraints = [lmi - self.t * np.eye(lmi.shape[0]) >> 0 for lmi in (*lmis, nominal)]
        constraints += [block << np.eye(problem.n_states) for block in blocks.Q_blocks]
        self._program = cp.Problem(cp.Maximize(self.t), constraints)

    def _expected(self, row: Matrix) -> cp.Expression:
        """𝓔_m(P) = Σ_{m'} Pr(m → m') P_{m'} for the row of mode m."""
        return sum(weight * P for weight, P in zip(row, self.P, strict=True) if weight > 0)

    def _mode_lmi(self, P: cp.Variable, expected: cp.Expression, loss: Matrix) -> cp.Expression:
        """The LMI of one mode (module docstring), ``loss`` its vector ℓ(m)."""
        blocks, problem = self.blocks, self.problem
        n, d = problem.n_states, problem.stacked_states
        middle = 2 * blocks.Q() - expected
        QS = blocks.QS_mean(loss)
        if not self.memoryless:
            return cp.bmat([[P, QS.T], [QS, middle]])
        targets = [problem.edges[k][1] for k in self.memoryless]
        R = blocks.spread_rows(self.memoryless, self.spread)
        D = blocks.spread_diagonal(
            [2 * blocks.Q_blocks[i] - expected[i * n : (i + 1) * n, i * n : (i + 1) * n] for i in targets]
        )
        extra = len(targets) * n
        return cp.bmat([[P, QS.T, R.T], [QS, middle, np.zeros((d, extra))], [R, np.zeros((extra, d)), D]])

    def solve(self, solver: str = "CLARABEL") -> SolveReport:
        """Solve; the report's objective is the margin t (a solution when positive)."""
        return solve(self._program, solver)

    def iterate(self, report: SolveReport) -> Iterate | None:
        """The gains of a solution (t > 0) with Q = P₀, the Lyapunov matrix of S, and P = P₀⁻¹; else None."""
        if not report.usable or not report.objective > 0:
            return None
        gains: Gains = self.blocks.iterate().gains
        Q = (self.nominal.value + self.nominal.value.T) / 2
        return Iterate(Q=Q, P=np.linalg.inv(Q), gains=gains)
