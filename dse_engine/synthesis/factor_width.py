"""The scalable design: the block-diagonal LMI with a block factor-width-two certificate.

The block-diagonal design (:mod:`dse_engine.synthesis.block_diagonal`) asks for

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

``objective="min_variance"`` poses the program of :mod:`dse_engine.synthesis.variance` on
the same pieces: 𝕄 = [[λ²(Q − I), (QS)ᵀ], [QS, Q]] (a congruence of its
[[Q − I, (QS)ᵀ/λ], [QS/λ, Q]]), so that Q − SᵀQS ⪰ I, and the cost
Σ_i tr(Σ_w Q_i) + tr Y_i with [[Y_i, Σ_i^{1/2}G_iᵀ], [G_iΣ_i^{1/2}, Q_i]] ⪰ 0,
one more (m_i + n)-sized cone per node: tr(VQ) bounds the steady-state MSE.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import cvxpy as cp
import numpy as np

from dse_engine.checks.verification import GainsCheck, Verification, verify_gains
from dse_engine.model.problem import Problem
from dse_engine.synthesis.block_diagonal import recover_iterate
from dse_engine.synthesis.sdp import Iterate, SolveReport, solve
from dse_engine.synthesis.variance import variance_cost

CERTIFICATE = "factor_width"  # the certificate's name, and the program's in a history row
Objective = Literal["feasible", "min_variance"]
PROGRAM_NAMES: dict[str, str] = {"feasible": CERTIFICATE, "min_variance": "factor_width_min_variance"}


class FactorWidthProgram:
    """The factor-width-two SDP of one problem at decay rate ``rate`` (None: 1, plain stability)."""

    def __init__(self, problem: Problem, rate: float | None = None, objective: Objective = "feasible"):
        self.problem = problem
        self.objective = objective
        A, n, N = problem.A, problem.n_states, problem.n_nodes
        self.rate_squared = cp.Parameter(nonneg=True, name="rate_squared")
        if objective == "min_variance":
            # λ²(Q − I) on top and Q below: Q − SᵀQS ⪰ I, the scale that makes tr(VQ) an MSE bound.
            top_margin, bottom_margin = self.rate_squared * np.eye(n), 0
        else:
            top_margin = bottom_margin = problem.options.margin * np.eye(n)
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
            top = self.rate_squared * self.Q_blocks[i] - top_margin
            if out_edges[i]:
                top = top - sum(gamma[k] for k in out_edges[i])
            bottom = self.Q_blocks[i] - bottom_margin
            if in_edges[i]:
                bottom = bottom - sum(delta[k] for k in in_edges[i])
            self.pieces.append((i, N + i, cp.bmat([[top, coupling.T], [coupling, bottom]])))
        # Q_i ⪰ I first: implied by the pieces of the min-variance program, yet without it (or in another
        # order) Clarabel fails on plants whose Q spans many decades, such as the paper's G_b at λ = 0.8.
        constraints = [block >> np.eye(n) for block in self.Q_blocks]
        if objective == "min_variance":
            cost, schur = variance_cost(problem, self.Q_blocks, self.G)
            constraints += schur
        else:
            cost = sum(cp.trace(block) for block in self.Q_blocks)
        constraints += [piece >> 0 for _, _, piece in self.pieces]
        self._program = cp.Problem(cp.Minimize(cost), constraints)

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
    check: GainsCheck | None  # of the gains, at ``rate`` when one was asked for
    rate: float | None
    objective: Objective = "feasible"
    certificate: str = CERTIFICATE

    @property
    def verification(self) -> Verification | None:
        return self.check.verification if self.check is not None else None

    @property
    def verified(self) -> bool:
        return self.check is not None and self.check.passed

    @property
    def program(self) -> str:
        """The name of its history row."""
        return PROGRAM_NAMES[self.objective]

    @property
    def sdp(self) -> str:
        return "block factor-width-two " + ("min-variance SDP" if self.objective == "min_variance" else "SDP")

    @property
    def message(self) -> str:
        sdp = self.sdp
        at = f" at rate {self.rate:.6g}" if self.rate is not None else ""
        if self.verified:
            rho = self.verification.spectral_radius
            return f"Verified gains from the {sdp}{at}: ρ(S) = {rho:.6g}."
        if self.report.infeasible:
            return (
                f"The {sdp}{at} is infeasible: this sum-of-2n×2n-blocks certificate does"
                " not exist (the full block-diagonal SDP is less conservative)."
            )
        if self.iterate is None:
            detail = f": {self.report.error}" if self.report.error else ""
            return f"The solver failed on the {sdp}{at} with status '{self.report.status}'{detail}."
        return f"No verified gains from the {sdp}{at}: {'; '.join(self.verification.reasons)}."


def design_factor_width(
    problem: Problem, rate: float | None = None, objective: Objective = "feasible"
) -> FactorWidthDesign:
    """Solve the factor-width-two SDP once and verify the gains it gives, from the gains alone.

    With ``rate``, the gains must pass :func:`verify` at that rate. ``objective="min_variance"``
    (needs ``problem.noise``) minimises the MSE bound tr(VQ) instead of Σ tr Q_i.
    """
    program = FactorWidthProgram(problem, rate, objective)
    report = program.solve()
    if not report.usable:
        return FactorWidthDesign(report, None, None, rate, objective)
    point = program.iterate()
    check = verify_gains(problem, point.gains, rate)
    return FactorWidthDesign(report, point, check, rate, objective)


@dataclass(frozen=True)
class FastestDesign:
    """Bisection on the certified rate: the best verified design and every solve tried."""

    best: FactorWidthDesign | None  # the smallest rate certified and re-checked; None if none was
    tried: tuple[FactorWidthDesign, ...]

    @property
    def rate(self) -> float | None:
        return self.best.rate if self.best else None


def fastest_factor_width(
    problem: Problem,
    *,
    low: float = 0.0,
    high: float = 1.0,
    tolerance: float = 1e-2,
    max_solves: int = 12,
    on_solve: Callable[[FactorWidthDesign], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> FastestDesign:
    """Bisect on λ in (low, high] for the smallest rate the factor-width program certifies.

    A rate counts as reached only when the solve is usable *and* the recovered
    gains pass :func:`verify` at it. The program is built once (λ²
    is a parameter). Bisection stops once high − low < tolerance or after
    ``max_solves`` solves; a failure at ``high`` ends it at once. ``on_solve`` sees each
    solve as it ends; ``should_stop`` returning True ends the bisection before the next one.
    """
    program = FactorWidthProgram(problem, high)
    tried: list[FactorWidthDesign] = []
    best: FactorWidthDesign | None = None
    rate = high
    while len(tried) < max_solves and not (should_stop is not None and should_stop()):
        program.set_rate(rate)
        report = program.solve()
        point = program.iterate() if report.usable else None
        check = verify_gains(problem, point.gains, rate) if point is not None else None
        tried.append(FactorWidthDesign(report, point, check, rate))
        if on_solve is not None:
            on_solve(tried[-1])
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
