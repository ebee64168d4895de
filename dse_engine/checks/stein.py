"""The Stein equation SᵀXS − X = −Q for large S, with level-3 BLAS.

scipy's ``solve_discrete_lyapunov`` (method "bilinear") maps the equation to a
continuous Lyapunov equation B̃ᵀY + YB̃ = C̃ by a Cayley transform, takes the real
Schur form of B̃ and calls LAPACK's ?TRSYL, which is unblocked (level 2): at
N·n_x = 1000 that one call is three quarters of the time. Here the same
transform and the same Schur form are used, and the quasi-triangular Sylvester
equation is solved recursively (as in Jonsson and Kågström's RECSY): split the
larger side where no 2×2 Schur block is cut, solve one half, fold it into the
other half's right-hand side with a matrix product, recurse; ?TRSYL only ever
sees blocks of at most ``BLOCK`` rows and columns.

Whenever ?TRSYL has to scale against overflow or perturb nearly singular
coefficients, this gives up and returns None, so the caller can fall back to
scipy's own solver and its warnings.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import LinAlgWarning, get_lapack_funcs, lu_factor, lu_solve, schur

from dse_engine.model.matrices import Matrix

BLOCK = 64  # largest ?TRSYL problem; measured about equally fast from 32 to 128


class _Unscaled(Exception):
    """?TRSYL returned scale < 1 or info ≠ 0: leave the case to scipy."""


def solve_stein(S: Matrix, Q: Matrix) -> Matrix | None:
    """X with SᵀXS − X = −Q (the Cayley transform of scipy's bilinear method), or None."""
    n = S.shape[0]
    identity = np.eye(n)
    # scipy's bilinear method with a = Sᵀ: B = (S − I)(S + I)⁻¹, C = 2 (Sᵀ + I)⁻¹ Q (S + I)⁻¹,
    # and X solves Bᵀ X + X B = −C.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)  # a singular S + I is answered just below
        plus = lu_factor(S + identity, check_finite=False)
    if not np.all(np.diag(plus[0])):
        return None  # S has an eigenvalue at −1: scipy's inverse raises there
    B = lu_solve(plus, S - identity)  # S − I and S + I commute
    C = 2.0 * lu_solve(plus, lu_solve(plus, Q, trans=1).T, trans=1).T
    R, U = schur(B.T, output="real")  # Bᵀ = U R Uᵀ, R upper quasi-triangular
    F = U.T @ (-C) @ U
    try:
        Y = _sylvester(R, R, F)  # R Y + Y Rᵀ = F
    except _Unscaled:
        return None
    return U @ Y @ U.T


def stein_pair(S: Matrix, V: Matrix, W: Matrix) -> tuple[Matrix, Matrix, np.ndarray] | None:
    """Σ with SΣSᵀ − Σ = −V and X with SᵀXS − X = −W from one factorisation, and the eigenvalues of S; or None.

    The two equations share the Cayley transform B = (S − I)(S + I)⁻¹ of :func:`solve_stein`: Σ's is that of
    Sᵀ, whose transform is Bᵀ. With Bᵀ = U R Uᵀ (one real Schur form), B = (UJ)(J Rᵀ J)(UJ)ᵀ for the reversal
    J, and J Rᵀ J is upper quasi-triangular again: one Schur form serves both solves (the descent on the exact
    MSE needs both at every step). The eigenvalues of S are (1 + β)/(1 − β) over those β of R.
    """
    n = S.shape[0]
    identity = np.eye(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        plus = lu_factor(S + identity, check_finite=False)
    if not np.all(np.diag(plus[0])) or not np.all(np.isfinite(S)):
        return None
    B = lu_solve(plus, S - identity)
    R, U = schur(B.T, output="real")
    reversed_R, reversed_U = R[::-1, ::-1].T, U[:, ::-1]  # J Rᵀ J and U J
    # X (a = S): C = 2 (Sᵀ + I)⁻¹ W (S + I)⁻¹, Bᵀ X + X B = −C.  Σ (a = Sᵀ): C' = 2 (S + I)⁻¹ V (Sᵀ + I)⁻¹.
    C = 2.0 * lu_solve(plus, lu_solve(plus, W, trans=1).T, trans=1).T
    C_sigma = 2.0 * lu_solve(plus, lu_solve(plus, V).T).T
    try:
        X = U @ _sylvester(R, R, U.T @ (-C) @ U) @ U.T
        sigma = reversed_U @ _sylvester(reversed_R, reversed_R, reversed_U.T @ (-C_sigma) @ reversed_U) @ reversed_U.T
    except _Unscaled:
        return None
    beta = np.linalg.eigvals(R) if n <= BLOCK else _quasi_triangular_eigenvalues(R)
    with np.errstate(divide="ignore", invalid="ignore"):
        eigenvalues = (1 + beta) / (1 - beta)
    return (sigma + sigma.T) / 2, (X + X.T) / 2, eigenvalues


def _quasi_triangular_eigenvalues(R: Matrix) -> np.ndarray:
    """The eigenvalues of a real quasi-triangular R from its 1×1 and 2×2 diagonal blocks."""
    values, k, n = [], 0, R.shape[0]
    while k < n:
        if k + 1 < n and R[k + 1, k] != 0:
            values.extend(np.linalg.eigvals(R[k : k + 2, k : k + 2]))
            k += 2
        else:
            values.append(R[k, k])
            k += 1
    return np.asarray(values, dtype=complex)


def _split(T: Matrix) -> int:
    """A cut near the middle of quasi-triangular T that does not split a 2×2 block."""
    k = T.shape[0] // 2
    return k + 1 if T[k, k - 1] != 0 else k


def _sylvester(A: Matrix, B: Matrix, C: Matrix) -> Matrix:
    """X with A X + X Bᵀ = C, for upper quasi-triangular A (m×m) and B (n×n)."""
    m, n = C.shape
    if max(m, n) <= BLOCK:
        trsyl = get_lapack_funcs("trsyl", (A, B, C))
        X, scale, info = trsyl(A, B, C, tranb="T")
        if info != 0 or scale != 1.0:
            raise _Unscaled
        return X
    X = np.empty_like(C)
    if m >= n:
        k = _split(A)
        # rows k: first (A22 X2 + X2 Bᵀ = C2), then rows :k with A12 X2 moved to the right.
        X[k:] = _sylvester(A[k:, k:], B, C[k:])
        X[:k] = _sylvester(A[:k, :k], B, C[:k] - A[:k, k:] @ X[k:])
    else:
        k = _split(B)
        # X Bᵀ = [X1 B11ᵀ + X2 B12ᵀ, X2 B22ᵀ]: columns k: first.
        X[:, k:] = _sylvester(A, B[k:, k:], C[:, k:])
        X[:, :k] = _sylvester(A, B[:k, :k], C[:, :k] - X[:, k:] @ B[:k, k:].T)
    return X
