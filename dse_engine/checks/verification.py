"""Independent check of a design: from the gains alone, never from solver output.

A design is accepted only when
1. W has the graph's sparsity and rows summing to 1 (the constraints of Theorem 1),
2. the error matrix S = W⊗A + LC − M̄ has spectral radius ρ(S) < 1, and
3. a Lyapunov certificate holds in floating point: X, the solution of the Stein
   equation SᵀXS − X = −I, is positive definite and X − SᵀXS, recomputed from
   X and S, is at least I/2 — by more than the rounding error of that product.
   V(e) = eᵀXe then decreases along e(t+1) = S e(t).

The decrease test is absolute on purpose: for S with an eigenvalue at (or
within rounding of) 1, the Stein solver still returns an X ≻ 0, huge along the
critical direction, whose *relative* residual is tiny; its absolute decrease
X − SᵀXS is then nowhere near I.

:func:`verify_gains` also returns the gains' :class:`~dse_engine.checks.evaluation.Evaluation`, which
keeps S, ρ(S) and the Stein solution, so that a design checks its final gains once and its
figures (:mod:`dse_engine.checks.performance`) reuse them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.evaluation import lyapunov_certificate as lyapunov_certificate  # the Stein certificate
from dse_engine.checks.evaluation import spectral_radius as spectral_radius
from dse_engine.model.gains import Gains, GainsLike
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem

ROW_SUM_TOLERANCE = 1e-9
MIN_DECREASE = 0.5  # λ_min(X − SᵀXS) must reach this; the exact solution gives 1
ROUNDING_SAFETY = 100.0  # margin over the first-order rounding bound of SᵀXS


class Verification(BaseModel):
    """The independent check of a design's gains (:func:`verify`)."""

    model_config = ConfigDict(frozen=True)

    passed: bool = Field(description="All checks below hold: only then is a design reported feasible.")
    spectral_radius: float = Field(description="ρ(S) of the error matrix rebuilt from the gains; < 1 when passed.")
    lyapunov_min_eigenvalue: float | None = Field(description="λ_min(X) of the Stein solution SᵀXS − X = −I.")
    lyapunov_decrease: float | None = Field(description="λ_min(X − SᵀXS), recomputed; ideally 1, at least 0.5.")
    lyapunov_rounding_bound: float | None = Field(description="Bound on the rounding error of X − SᵀXS.")
    max_row_sum_error: float = Field(description="max_i |Σ_j ϖ_ij − 1|.")
    structure_ok: bool = Field(description="W has the graph's support and rows summing to 1.")
    reasons: tuple[str, ...] = Field(description="Why it did not pass; empty when it passed.")

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


def certified_rate(S: Matrix, Q: Matrix) -> float | None:
    """The smallest λ with SᵀQS ⪯ λ²Q, i.e. ‖R S R⁻¹‖₂ for Q = RᵀR; None when Q is not positive definite.

    Recomputed from the matrices alone, so it never trusts a solver's λ.
    """
    Q = (Q + Q.T) / 2
    try:
        R = np.linalg.cholesky(Q).T  # Q = RᵀR
    except np.linalg.LinAlgError:
        return None
    similar = R @ np.linalg.solve(R.T, S.T).T  # R S R⁻¹ without forming R⁻¹
    rate = float(np.linalg.norm(similar, 2))
    # ‖·‖₂ of the computed product carries relative rounding of order n·ε·κ(R); stay above it.
    condition = float(np.linalg.cond(R))
    return rate * (1.0 + 100.0 * S.shape[0] * np.finfo(float).eps * condition)


def lyapunov_decrease(S: Matrix, X: Matrix) -> tuple[float, float]:
    """λ_min(X − SᵀXS) and a bound on the floating-point error of computing it."""
    difference = X - S.T @ X @ S
    decrease = float(np.linalg.eigvalsh((difference + difference.T) / 2)[0])
    size = S.shape[0]
    rounding = ROUNDING_SAFETY * size * np.finfo(float).eps * _norm(X) * (1.0 + _norm(S) ** 2)
    return decrease, rounding


def _norm(matrix: Matrix) -> float:
    """The spectral norm from a symmetric eigenvalue problem instead of an SVD (3× faster at 1000)."""
    if matrix.size == 0:
        return 0.0
    symmetric = matrix if np.array_equal(matrix, matrix.T) else matrix.T @ matrix
    extremes = np.abs(np.linalg.eigvalsh(symmetric)[[0, -1]])
    return float(extremes.max() if symmetric is matrix else np.sqrt(extremes.max()))


def check_structure(problem: Problem, W: Matrix) -> tuple[bool, float, list[str]]:
    """W[i, j] ≠ 0 only for j = i or an edge j → i, and W 1 = 1."""
    reasons = []
    allowed = np.eye(problem.n_nodes, dtype=bool)
    for source, target in problem.edges:
        allowed[target, source] = True
    if np.any(W[~allowed] != 0):
        i, j = np.argwhere((W != 0) & ~allowed)[0]
        reasons.append(
            f"W[{i}][{j}] = {W[i, j]:.3g} but there is no edge '{problem.node_ids[j]}' → '{problem.node_ids[i]}'"
        )
    row_error = float(np.max(np.abs(W.sum(axis=1) - 1.0)))
    if row_error > ROW_SUM_TOLERANCE:
        reasons.append(f"rows of W must sum to 1; the largest deviation is {row_error:.3g}")
    return not reasons, row_error, reasons


ErrorDynamics = Evaluation  # the synthesis stages' name for the Evaluation of a point's gains


def error_dynamics(problem: Problem, gains: GainsLike) -> Evaluation:
    """The Evaluation of ``gains``, whose S and ρ(S) are built from the gains alone."""
    return Evaluation(problem, gains)


@dataclass(frozen=True, eq=False)
class GainsCheck:
    """:func:`verify_gains`'s answer: the :class:`Verification` and the Evaluation it read S, ρ(S) and X from."""

    dynamics: Evaluation
    rate: float | None  # the rate checked; None: plain stability
    verification: Verification

    @property
    def stein(self) -> Matrix | None:
        """The X it checked: X − (S/rate)ᵀX(S/rate) = I (S itself without a rate)."""
        return self.dynamics.stein(self.rate)

    @property
    def passed(self) -> bool:
        return self.verification.passed

    @property
    def S(self) -> Matrix:
        return self.dynamics.S


def verify(problem: Problem, gains: GainsLike, rate: float | None = None) -> Verification:
    """Check the gains independently of how they were found.

    With ``rate`` the claim checked is a decay rate: ρ(S) < rate, and the Stein
    certificate is computed for S/rate, so X − (S/rate)ᵀX(S/rate) ⪰ I/2 is a
    Lyapunov function decaying at least as fast as rate², found from the gains
    alone. ``spectral_radius`` is ρ(S) itself either way.
    """
    return verify_gains(problem, gains, rate).verification


def verify_gains(problem: Problem, gains: GainsLike | Evaluation, rate: float | None = None) -> GainsCheck:
    """:func:`verify`, keeping the gains' Evaluation; given one it checks those gains and reuses what it has
    computed (S, ρ(S), the Stein solution at ``rate``) instead of computing it again."""
    dynamics = gains if isinstance(gains, Evaluation) else error_dynamics(problem, gains)
    structure_ok, row_error, reasons = check_structure(problem, dynamics.gains.W)
    S, rho = dynamics.S, dynamics.spectral_radius
    if rate is None:
        scaled, named = S, "S"
        if not rho < 1:
            reasons.append(f"ρ(S) = {rho:.9g} ≥ 1: the estimation error does not converge")
    else:
        scaled, named = S / rate, "(S/rate)"
        if not rho < rate:
            reasons.append(f"ρ(S) = {rho:.9g} ≥ {rate:.9g}: the claimed rate is not reached")
    X = dynamics.stein(rate)
    min_eigenvalue = decrease = rounding = None
    if X is None:
        reasons.append(f"the Stein equation {named}ᵀX{named} − X = −I has no usable solution")
    else:
        min_eigenvalue = float(np.linalg.eigvalsh(X)[0])
        decrease, rounding = lyapunov_decrease(scaled, X)
        if not min_eigenvalue > 0:
            reasons.append(f"the Lyapunov matrix X is not positive definite (λ_min = {min_eigenvalue:.3g})")
        if not decrease >= MIN_DECREASE:
            reasons.append(
                f"X − {named}ᵀX{named} has λ_min = {decrease:.3g}, below {MIN_DECREASE}: no Lyapunov decrease"
            )
        elif not rounding < decrease:
            reasons.append(
                f"X − {named}ᵀX{named} ≥ {decrease:.3g}·I is not resolved in floating point"
                f" (rounding bound {rounding:.3g})"
            )
    verification = Verification(
        passed=not reasons,
        spectral_radius=rho,
        lyapunov_min_eigenvalue=min_eigenvalue,
        lyapunov_decrease=decrease,
        lyapunov_rounding_bound=rounding,
        max_row_sum_error=row_error,
        structure_ok=structure_ok,
        reasons=tuple(reasons),
    )
    return GainsCheck(dynamics, rate, verification)


def final_check(problem: Problem, gains: Gains, check: GainsCheck | None = None) -> GainsCheck:
    """The check of a design's final ``gains`` at plain stability: ``check`` itself when it is that one,
    a check reusing its S and ρ(S) when it is of the same gains at a rate, else a check from scratch."""
    if check is None or not check.dynamics.of(gains):
        return verify_gains(problem, gains)
    return check if check.rate is None else verify_gains(problem, check.dynamics)
