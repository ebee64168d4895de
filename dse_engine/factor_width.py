"""The scalable design: the block-diagonal LMI with a block factor-width-two certificate.

The block-diagonal design (:mod:`dse_engine.block_diagonal`) asks for

    𝕄 = [[λ²Q, (QS)ᵀ], [QS, Q]] ⪰ margin·I,   Q = diag(Q_i) ⪰ I,

with G_i = Q_iL_i and H_ij = Q_iZ_ij free (λ = 1 for plain stability). 𝕄 has
2N block rows of size n; besides the diagonal, its only nonzero blocks are
(QS)_ii at (N+i, i) and H_ij at (N+i, j) for each edge j → i. Here 𝕄 − margin·I
is asked to be a *sum* of PSD 2n×2n pieces, one per pair of block rows that 𝕄
couples (Zheng, Fantuzzi, Papachristodoulou, "Block factor-width-two matrices
and their applications to semidefinite and sum-of-squares optimization",
arXiv:1909.11076):

    node i:     [[λ²Q_i − margin·I − Σ_{i→k} Γ_ki,  (QS)_iiᵀ],
                 [(QS)_ii,  Q_i − margin·I − Σ_{j→i} Δ_ij]]     ⪰ 0   (rows i, N+i)
    edge j → i: [[Γ_ij, H_ijᵀ], [H_ij, Δ_ij]]                  ⪰ 0   (rows j, N+i)

with Γ_ij, Δ_ij free symmetric splits of the shared diagonal blocks (the node
piece takes the rest; any slack it could leave is PSD and block diagonal, so
it loses nothing to make the split exact). A sum of PSD matrices is PSD, so a
solution satisfies the block-diagonal LMI itself: it is a valid, more
conservative certificate. Every cone is 2n×2n and there are N + |edges| of
them, so the cost grows linearly with the network where the full LMI's
chordal decomposition does not.

The program is built as a list of small cvxpy constraints; λ² is a parameter,
so bisection on the rate (:func:`fastest_factor_width`) re-solves without
rebuilding. Gains are recovered as in the block-diagonal design:
L_i = Q_i⁻¹G_i, M_ij = Q_i⁻¹H_ij, W = I.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from dse_engine.block_diagonal import recover_iterate
from dse_engine.problem import Problem
from dse_engine.sdp import Iterate, SolveReport, solve
from dse_engine.verification import Verification, verify

CERTIFICATE = "factor_width"  # the name of this program in a history row


class FactorWidthProgram:
    """The factor-width-two SDP of one problem at decay rate ``rate`` (None: 1, plain stability)."""

    def __init__(self, problem: Problem, rate: float | None = None):
        self.problem = problem
        A, n, N = problem.A, problem.n_states, problem.n_nodes
        margin = problem.options.margin * np.eye(n)
        self.rate_squared = cp.Parameter(nonneg=True, name="rate_squared")
        self.set_rate(rate)
        self.Q_blocks = [cp.Variable((n, n), symmetric=True, name=f"Q_{i}") for i in range(N)]
        self.G = [cp.Variable((n, c.shape[0]), name=f"G_{i}") if c.shape[0] else None for i, c in enumerate(problem.C)]
        self.H = [cp.Variable((n, n), name=f"H_{t}_{s}") for s, t in problem.edges]
        # Γ (source side, block row j) and Δ (target side, block row N+i) of each edge piece.
        gamma = [cp.Variable((n, n), symmetric=True, name=f"Gamma_{t}_{s}") for s, t in problem.edges]
        delta = [cp.Variable((n, n), symmetric=True, name=f"Delta_{t}_{s}") for s, t in problem.edges]

        # (block row a, block row b, 2n×2n piece): 𝕄 − margin·I = Σ E_abᵀ piece E_ab.
        self.pieces: list[tuple[int, int, cp.Expression]] = []
        for k, (s, t) in enumerate(problem.edges):
            self.pieces.append((s, N + t, cp.bmat([[gamma[k], self.H[k].T], [self.H[k], delta[k]]])))
        out_edges: list[list[int]] = [[] for _ in range(N)]
        in_edges: list[list[int]] = [[] for _ in range(N)]
        for k, (s, t) in enumerate(problem.edges):
            out_edges[s].append(k)
            in_edges[t].append(k)
        for i in range(N):
            coupling = self.Q_blocks[i] @ A
            if self.G[i] is not None:
                coupling = coupling + self.G[i] @ problem.C[i]
            if in_edges[i]:
                coupling = coupling - sum(self.H[k] for k in in_edges[i])
            top = self.rate_squared * self.Q_blocks[i] - margin
            if out_edges[i]:
                top = top - sum(gamma[k] for k in out_edges[i])
            bottom = self.Q_blocks[i] - margin
            if in_edges[i]:
                bottom = bottom - sum(delta[k] for k in in_edges[i])
            self.pieces.append((i, N + i, cp.bmat([[top, coupling.T], [coupling, bottom]])))
        constraints = [block >> np.eye(n) for block in self.Q_blocks]
        constraints += [piece >> 0 for _, _, piece in self.pieces]
        objective = cp.Minimize(sum(cp.trace(block) for block in self.Q_blocks))
        self._program = cp.Problem(objective, constraints)

    def set_rate(self, rate: float | None) -> None:
        """Certify SᵀQS ⪯ rate²·Q at the next solve (None: plain stability, rate 1)."""
        self.rate = 1.0 if rate is None else float(rate)
        self.rate_squared.value = self.rate**2

    def solve(self) -> SolveReport:
        return solve(self._program)

    def iterate(self) -> Iterate:
        """Q = diag(Q_i), P = Q⁻¹ and the recovered gains of the last usable solve."""
        return recover_iterate(self.problem, self.Q_blocks, self.G, self.H)


@dataclass(frozen=True)
class FactorWidthDesign:
    """One solve of the factor-width program and the independent check of its gains."""

    report: SolveReport
    iterate: Iterate | None  # None when the solve was not usable
    verification: Verification | None  # of the gains, at ``rate`` when one was asked for
    rate: float | None
    certificate: str = CERTIFICATE

    @property
    def verified(self) -> bool:
        return self.verification is not None and self.verification.passed

    @property
    def message(self) -> str:
        at = f" at rate {self.rate:.6g}" if self.rate is not None else ""
        if self.verified:
            rho = self.verification.spectral_radius
            return f"Verified gains from the block factor-width-two SDP{at}: ρ(S) = {rho:.6g}."
        if self.report.infeasible:
            return (
                f"The block factor-width-two SDP{at} is infeasible: this sum-of-2n×2n-blocks certificate does"
                " not exist (the full block-diagonal SDP is less conservative)."
            )
        if self.iterate is None:
            detail = f": {self.report.error}" if self.report.error else ""
            return (
                f"The solver failed on the block factor-width-two SDP{at} with status '{self.report.status}'{detail}."
            )
        return f"No verified gains from the block factor-width-two SDP{at}: {'; '.join(self.verification.reasons)}."


def design_factor_width(problem: Problem, rate: float | None = None) -> FactorWidthDesign:
    """Solve the factor-width-two SDP once and verify the gains it gives, from the gains alone.

    With ``rate``, the gains must pass :func:`verify` at that rate.
    """
    program = FactorWidthProgram(problem, rate)
    report = program.solve()
    if not report.usable:
        return FactorWidthDesign(report, None, None, rate)
    point = program.iterate()
    check = verify(problem, point.gains, rate)
    return FactorWidthDesign(report, point, check, rate)


@dataclass(frozen=True)
class FastestDesign:
    """Bisection on the certified rate: the best verified design and every solve tried."""

    best: FactorWidthDesign | None  # the smallest rate certified and re-checked; None if none was
    tried: tuple[FactorWidthDesign, ...]

    @property
    def rate(self) -> float | None:
        return self.best.rate if self.best else None


def fastest_factor_width(
    problem: Problem, *, low: float = 0.0, high: float = 1.0, tolerance: float = 1e-2, max_solves: int = 12
) -> FastestDesign:
    """Bisect on λ in (low, high] for the smallest rate the factor-width program certifies.

    A rate counts as reached only when the solve is usable *and* the recovered
    gains pass :func:`verify` at it. The program is built once (λ²
    is a parameter). Bisection stops once high − low < tolerance or after
    ``max_solves`` solves; a failure at ``high`` ends it at once.
    """
    program = FactorWidthProgram(problem, high)
    tried: list[FactorWidthDesign] = []
    best: FactorWidthDesign | None = None
    rate = high
    while len(tried) < max_solves:
        program.set_rate(rate)
        report = program.solve()
        point = program.iterate() if report.usable else None
        check = verify(problem, point.gains, rate) if point is not None else None
        tried.append(FactorWidthDesign(report, point, check, rate))
        if tried[-1].verified:
            best, high = tried[-1], rate
        elif best is None:
            break  # not even the top of the bracket is certified
        else:
            low = rate
        if high - low < tolerance:
            break
        rate = (low + high) / 2
    return FastestDesign(best, tuple(tried))
