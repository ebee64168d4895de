"""Independent check of a design: from the gains alone, never from solver output.

A design is accepted only when
1. W has the graph's sparsity and rows summing to 1 (the constraints of Theorem 1),
2. the error matrix S = W⊗A + LC − M̄ has spectral radius ρ(S) < 1, and
3. the Stein equation SᵀXS − X = −I has a solution X ≻ 0 with a small residual
   (a Lyapunov certificate: V(e) = eᵀXe decreases along e(t+1) = S e(t)).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_lyapunov

from dse_engine.gains import Gains, error_matrix
from dse_engine.matrices import Matrix
from dse_engine.problem import Problem

ROW_SUM_TOLERANCE = 1e-9
RESIDUAL_TOLERANCE = 1e-8


@dataclass(frozen=True)
class Verification:
    passed: bool
    spectral_radius: float
    lyapunov_min_eigenvalue: float | None
    lyapunov_residual: float | None
    max_row_sum_error: float
    structure_ok: bool
    reasons: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["reasons"] = list(self.reasons)
        return data


def spectral_radius(S: Matrix) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(S)))) if S.size else 0.0


def lyapunov_certificate(S: Matrix) -> tuple[Matrix | None, float | None]:
    """Solve SᵀXS − X = −I; return X (symmetrised) and the relative residual.

    Returns ``(None, None)`` when the equation is singular (an eigenvalue pair of
    S with λ_i λ_j = 1), which also means S is not Schur stable.
    """
    identity = np.eye(S.shape[0])
    try:
        X = solve_discrete_lyapunov(S.T, identity)
    except (np.linalg.LinAlgError, ValueError):
        return None, None
    X = (X + X.T) / 2
    if not np.all(np.isfinite(X)):
        return None, None
    residual = np.linalg.norm(S.T @ X @ S - X + identity) / (
        1.0 + np.linalg.norm(X) * (1.0 + np.linalg.norm(S) ** 2)
    )
    return X, float(residual)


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


def verify(problem: Problem, gains: Gains) -> Verification:
    """Check the gains independently of how they were found."""
    structure_ok, row_error, reasons = check_structure(problem, gains.W)
    S = error_matrix(problem, gains)
    rho = spectral_radius(S)
    if not rho < 1:
        reasons.append(f"ρ(S) = {rho:.9g} ≥ 1: the estimation error does not converge")
    X, residual = lyapunov_certificate(S)
    min_eigenvalue = None
    if X is None:
        reasons.append("the Stein equation SᵀXS − X = −I has no unique solution")
    else:
        min_eigenvalue = float(np.linalg.eigvalsh(X)[0])
        if not min_eigenvalue > 0:
            reasons.append(f"the Lyapunov matrix X is not positive definite (λ_min = {min_eigenvalue:.3g})")
        if not residual <= RESIDUAL_TOLERANCE:
            reasons.append(f"the Stein equation residual {residual:.3g} exceeds {RESIDUAL_TOLERANCE:g}")
    return Verification(
        passed=not reasons,
        spectral_radius=rho,
        lyapunov_min_eigenvalue=min_eigenvalue,
        lyapunov_residual=residual,
        max_row_sum_error=row_error,
        structure_ok=structure_ok,
        reasons=tuple(reasons),
    )
