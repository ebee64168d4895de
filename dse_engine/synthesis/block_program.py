"""The block-diagonal programs: one LMI on the block variables, imposed whole or as a sum of small pieces.

With Q = diag(Q_i) and the variables of :mod:`dse_engine.synthesis.blocks`, every objective asks for

    𝕄 = [[a·Q − D, c·(QS)ᵀ], [c·QS, Q − E]] ⪰ 0

- ``feasible`` (a decay rate λ; λ = 1 is plain stability): a = (λ/s)², c = 1, D = E = margin·I, so
  SᵀQS ⪯ λ²Q strictly; minimise Σ tr Q̃_i (the scale of Q is free, so Q̃_i ⪰ I loses nothing and keeps
  Q well conditioned). The smallest feasible λ is found by bisection
  (:mod:`dse_engine.synthesis.bisection`): the feasible set shrinks as λ falls. Near that λ the least
  Σ tr Q̃_i sits on the boundary of the feasible set, where the solver fails: ``margin`` does better.
- ``margin`` (a decay rate λ): a = 1, c = s/λ, D = t·I, E = 0, each Q̃_i ⪯ I; maximise t. A solution with
  t > 0 has SᵀQS ≺ λ²Q, and t < 0 says λ is out of reach of these coordinates: the program is well posed at
  every λ, so it does not fail near the smallest feasible rate the way ``feasible`` does, and its Q̃ stays well
  conditioned. The rate descent of
  ``fastest`` (:meth:`dse_engine.synthesis.rate.RateSearch.rate_descent`) solves it. Lossless, full cone only.
- ``min_variance``: a = 1, c = s/λ, D = T⁻ᵀT⁻¹ (I unscaled), E = 0, so that (S/λ)ᵀQ(S/λ) ⪯ Q − I gives
  both SᵀQS ⪯ λ²Q and Q − SᵀQS ⪰ I (one LMI: two sharing Q left Clarabel without an interior to
  follow). With V = (1⊗I)Σ_w(1⊗I)ᵀ + blkdiag(L_iΣ_iL_iᵀ), tr Σ_e ≤ tr(VQ) = Σ_i tr(Σ_w Q_i) +
  Σ_i tr(Σ_i L_iᵀQ_iL_i) (:mod:`dse_engine.checks.performance`); with G_i = Q_iL_i the last terms are
  bounded by tr Y_i through [[Y_i, Σ_i^{1/2}G_iᵀ], [G_iΣ_i^{1/2}, Q_i]] ⪰ 0. Minimise that bound.

The cone (``cone``):

- ``full``: 𝕄 ⪰ 0 as one PSD cone of size 2N·n (Clarabel's chordal decomposition exploits the graph's
  sparsity).
- ``factor_width``: 𝕄 as a *sum* of PSD 2n×2n pieces, one per pair of block rows that 𝕄 couples
  (Zheng, Fantuzzi, Papachristodoulou, "Block factor-width-two matrices and their applications to
  semidefinite and sum-of-squares optimization", arXiv:1909.11076)::

      node i:     [[a·Q_i − D_i − Σ_{i→k} Γ_ki, c·(QS)_iiᵀ], [c·(QS)_ii, Q_i − E_i − Σ_{j→i} Δ_ij]] ⪰ 0
      edge j → i: [[Γ_ij, c·H_ijᵀ], [c·H_ij, Δ_ij]] ⪰ 0

  with Γ_ij, Δ_ij free symmetric splits of the shared diagonal blocks (any slack the node piece could
  leave is PSD and block diagonal, so making the split exact loses nothing). A sum of PSD matrices is
  PSD, so a solution satisfies the full LMI: a valid, more conservative certificate, with N + |edges|
  cones of size 2n whose cost grows linearly with the network.

Lost messages (options.link_loss with some p_k > 0; :mod:`dse_engine.synthesis.blocks`): the mean-square
decrease λ²Q − S̄ᵀQS̄ − Σ_k c_k G_kᵀQG_k ≻ 0, c_k = p_k(1 − p_k), is linear by a Schur complement with one
n×n block Q_{i(k)} per lossy edge (G_kᵀQG_k = R_kᵀQ_i⁻¹R_k since R_k = QG_k lives in block row i)::

    [[a·Q − D, c·(QS̄)ᵀ, c·√c_1 R_1ᵀ, …], [c·QS̄, Q − E, 0, …], [c·√c_k R_k, 0, Q_{i(k)} − E_{i(k)}], …] ⪰ 0

with a, c, D, E as above: ``feasible`` certifies a mean-square rate λ (E‖e(t)‖² ≤ c·λ^{2t}), ``min_variance``
gives Q − T*(Q) ⪰ I, T* the adjoint of the second-moment map, and so tr(VQ) bounds the lossy steady-state MSE
(:func:`dse_engine.checks.loss.lossy_mse_bound`). The same Q must also decrease without loss (SᵀQS ⪯ λ²Q,
a second cone): gains designed for the loss alone can be unstable when no message is lost, and a design must
verify at p = 0 too. Full cone only. Without loss (None or every p_k = 0) the programs are exactly those above.

For ``feasible``, λ and the margin are cvxpy Parameters (for ``margin``, c = s/λ): a program is compiled once
and every step of a search in the same coordinates only re-solves it. The min-variance program is built for one
rate, with c a constant: as a Parameter its coefficients differ in the last bit, and on the paper's G_b (Q spanning
seven decades) that moves Clarabel's answer in the fourth digit. The constraint order is part of the program,
too: Clarabel is sensitive to it (below).
"""

from __future__ import annotations

from typing import Literal

import cvxpy as cp
import numpy as np
from scipy.linalg import sqrtm

from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.blocks import BlockVariables
from dse_engine.synthesis.solver import Iterate, SolveReport, solve

Goal = Literal["feasible", "margin", "min_variance"]
Cone = Literal["full", "factor_width"]


class BlockProgram:
    """The block-diagonal program of one problem for ``goal``, its LMI imposed as ``cone`` says (module docstring).

    ``scalings`` and ``plant_scaled`` choose the coordinates of :class:`~dse_engine.synthesis.blocks.BlockVariables`.
    """

    def __init__(
        self,
        problem: Problem,
        goal: Goal = "feasible",
        cone: Cone = "full",
        scalings: list[Matrix] | None = None,
        plant_scaled: bool = False,
        rate: float | None = None,
    ):
        self.problem, self.goal, self.cone = problem, goal, cone
        self.blocks = blocks = BlockVariables(problem, scalings, plant_scaled)
        self.rate = 1.0 if rate is None else float(rate)  # λ; a feasibility program's is set again by solve
        self.rate_squared = cp.Parameter(nonneg=True, value=(self.rate / blocks.scale) ** 2, name="rate_squared")
        self.margin = cp.Parameter(nonneg=True, value=problem.options.margin, name="margin")
        self.inverse_rate = blocks.scale / self.rate  # c = s/λ of the min-variance program
        self.pieces: list[tuple[int, int, cp.Expression]] = []  # factor_width: (block row, block row, piece)
        self.loss = problem.link_loss if problem.loses_messages else None
        if self.loss is not None and cone != "full":
            raise ValueError("the lossy block program is imposed as one full cone only")
        n = problem.n_states
        if goal == "margin":
            if self.loss is not None or cone != "full":
                raise ValueError("the margin program is lossless and imposed as one full cone")
            self._program = self._margin_program()
            return
        lower_bounds = [block >> np.eye(n) for block in blocks.Q_blocks]
        if goal == "min_variance":
            cost, schur = mse_bound_cost(problem, blocks)
        else:
            cost, schur = sum(cp.trace(block) for block in blocks.Q_blocks), []
        if cone == "full":
            # The cone first, then Q̃_i ⪰ I (implied, and left out, for min_variance). With loss, the lossy LMI and
            # the same Q's decrease without loss: gains designed for loss alone can be unstable when none is lost.
            cones = [self._full_lmi()] if self.loss is None else [self._lossy_lmi(), self._nominal_lmi()]
            constraints = [*cones, *schur] if goal == "min_variance" else [*cones, *lower_bounds]
        else:
            # Q_i ⪰ I first: implied by the pieces of the min-variance program, yet without it (or in another
            # order) Clarabel fails on plants whose Q spans many decades, such as the paper's G_b at λ = 0.8.
            constraints = [*lower_bounds, *schur, *(piece >> 0 for piece in self._pieces())]
        self._program = cp.Problem(cp.Minimize(cost), constraints)

    def _margin_program(self) -> cp.Problem:
        """max t s.t. [[Q̃ − t·I, c·(Q̃S̃)ᵀ], [c·Q̃S̃, Q̃]] ⪰ 0 and Q̃_i ⪯ I, c = s/λ a Parameter (module docstring)."""
        blocks, n = self.blocks, self.problem.n_states
        self.margin_t = cp.Variable(name="margin_t")
        self.coupling_scale = cp.Parameter(nonneg=True, value=self.inverse_rate, name="coupling_scale")
        Q, QS, c = blocks.Q(), blocks.QS(), self.coupling_scale
        lmi = cp.bmat([[Q - self.margin_t * np.eye(self.problem.stacked_states), c * QS.T], [c * QS, Q]]) >> 0
        return cp.Problem(cp.Maximize(self.margin_t), [lmi, *(block << np.eye(n) for block in blocks.Q_blocks)])

    def _full_lmi(self) -> cp.Constraint:
        blocks = self.blocks
        Q, QS = blocks.Q(), blocks.QS()
        if self.goal == "min_variance":
            c = self.inverse_rate
            return cp.bmat([[Q - blocks.offset(), c * QS.T], [c * QS, Q]]) >> 0
        lmi = cp.bmat([[self.rate_squared * Q, QS.T], [QS, Q]])
        return lmi - self.margin * np.eye(2 * self.problem.stacked_states) >> 0

    def _nominal_lmi(self) -> cp.Constraint:
        """With loss: SᵀQS ⪯ λ²Q strictly (margin·I), the same Q's decrease when no message is lost."""
        Q, QS = self.blocks.Q(), self.blocks.QS()
        if self.goal == "min_variance":
            c = self.inverse_rate
            lmi = cp.bmat([[Q, c * QS.T], [c * QS, Q]])
        else:
            lmi = cp.bmat([[self.rate_squared * Q, QS.T], [QS, Q]])
        return lmi - self.margin * np.eye(2 * self.problem.stacked_states) >> 0

    def _lossy_lmi(self) -> cp.Constraint:
        """The mean-square LMI of lost messages (module docstring), one extra block row per lossy edge."""
        blocks, problem, loss = self.blocks, self.problem, self.loss
        n, d = problem.n_states, problem.stacked_states
        lossy = [k for k in range(len(problem.edges)) if loss[k] > 0]
        m = len(lossy)
        c = self.inverse_rate if self.goal == "min_variance" else 1.0
        R = blocks.spread_rows(lossy, [c * np.sqrt(loss[k] * (1 - loss[k])) for k in lossy])
        D = blocks.spread_diagonal([blocks.Q_blocks[problem.edges[k][1]] for k in lossy])
        Q, QS = blocks.Q(), blocks.QS_mean(loss)
        top = Q - blocks.offset() if self.goal == "min_variance" else self.rate_squared * Q
        lmi = cp.bmat([[top, c * QS.T, R.T], [c * QS, Q, np.zeros((d, m * n))], [R, np.zeros((m * n, d)), D]])
        if self.goal == "min_variance":
            return lmi >> 0
        return lmi - self.margin * np.eye(2 * d + m * n) >> 0

    def _pieces(self) -> list[cp.Expression]:
        """The 2n×2n pieces whose sum is 𝕄: one per edge, then one per node."""
        problem, blocks = self.problem, self.blocks
        n, N = problem.n_states, problem.n_nodes
        if self.goal == "min_variance":
            top_scale, bottom_offset = 1.0, 0
        else:
            top_scale, bottom_offset = self.rate_squared, self.margin * np.eye(n)

        def coupled(block: cp.Expression) -> cp.Expression:  # c·block
            return self.inverse_rate * block if self.goal == "min_variance" and self.inverse_rate != 1 else block

        # Γ (source side, block row j) and Δ (target side, block row N+i) of each edge piece.
        gamma = [cp.Variable((n, n), symmetric=True, name=f"Gamma_{t}_{s}") for s, t in problem.edges]
        delta = [cp.Variable((n, n), symmetric=True, name=f"Delta_{t}_{s}") for s, t in problem.edges]
        for k, (s, t) in enumerate(problem.edges):
            H = coupled(blocks.H[k])
            self.pieces.append((s, N + t, cp.bmat([[gamma[k], H.T], [H, delta[k]]])))
        for i in range(N):
            coupling = coupled(blocks.coupling(i))
            top_offset = blocks.offset(i) if self.goal == "min_variance" else bottom_offset
            top = top_scale * blocks.Q_blocks[i] - top_offset
            if problem.out_edges[i]:
                top = top - sum(gamma[k] for k in problem.out_edges[i])
            bottom = blocks.Q_blocks[i] - bottom_offset
            if problem.in_edges[i]:
                bottom = bottom - sum(delta[k] for k in problem.in_edges[i])
            self.pieces.append((i, N + i, cp.bmat([[top, coupling.T], [coupling, bottom]])))
        return [piece for _, _, piece in self.pieces]

    def solve(
        self,
        rate: float | None = None,
        margin_scale: float = 1.0,
        solver: str = "CLARABEL",
        max_iterations: int | None = None,
        quick: bool = False,
    ) -> SolveReport:
        """Solve, a feasibility or margin program at decay rate ``rate`` (None: as before; 1 is plain stability),
        with ``margin_scale`` × options.margin, in at most ``max_iterations`` (None: the solver's default),
        in Clarabel's quick settings if ``quick``."""
        if rate is not None and rate != self.rate:
            if self.goal == "min_variance":
                raise ValueError("a min-variance program's rate is fixed when it is built")
            self.rate = float(rate)
            self.rate_squared.value = (self.rate / self.blocks.scale) ** 2
            if self.goal == "margin":
                self.coupling_scale.value = self.blocks.scale / self.rate
        self.margin.value = self.problem.options.margin * margin_scale
        return solve(self._program, solver, max_iterations, quick)

    def iterate(self) -> Iterate:
        """Q, P = Q⁻¹ and the gains of the last usable solve."""
        return self.blocks.iterate()


def _root(sigma: Matrix) -> Matrix:
    root = np.real(sqrtm((sigma + sigma.T) / 2)) if sigma.size else sigma
    return (root + root.T) / 2


def mse_bound_cost(problem: Problem, blocks: BlockVariables) -> tuple[cp.Expression, list[cp.Constraint]]:
    """Σ_i tr(Σ_w Q_i) + tr Y_i and the Schur blocks that make tr Y_i ≥ tr(Σ_i^{1/2}L_iᵀQ_iL_iΣ_i^{1/2}).

    In the coordinates of ``blocks``: tr(Σ_wQ_i) = tr(T_iΣ_wT_iᵀQ̃_i) and L_iᵀQ_iL_i = s²G̃_iᵀQ̃_i⁻¹G̃_i.
    """
    noise = problem.noise
    T = blocks.T or [np.eye(problem.n_states)] * problem.n_nodes
    cost = sum(cp.trace((T_i @ noise.process @ T_i.T) @ q) for T_i, q in zip(T, blocks.Q_blocks, strict=True))
    schur = []
    for i, (q, g) in enumerate(zip(blocks.Q_blocks, blocks.G, strict=True)):
        if g is None or not np.any(noise.measurement[i]):
            continue
        root = _root(noise.measurement[i])
        Y = cp.Variable(root.shape, symmetric=True, name=f"Y_{i}")
        coupling = blocks.scale * g @ root
        schur.append(cp.bmat([[Y, coupling.T], [coupling, q]]) >> 0)
        cost = cost + cp.trace(Y)
    return cost, schur
