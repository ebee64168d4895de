"""Detectability of (C, A) for discrete-time systems.

(C, A) is detectable when every eigenvalue λ of A with |λ| ≥ 1 is observable:
rank [A − λI; C] = n (the PBH test). Evaluating that rank at computed
eigenvalues is fragile for defective ones (a Jordan block of size k moves its
computed eigenvalues by ε^{1/k}), so the test is done in its equivalent
subspace form: the unobservable subspace 𝒩 — the largest A-invariant subspace
inside ker C — is computed with orthogonal bases and SVD rank decisions, and
the modes that fail the PBH test are exactly the eigenvalues of A restricted to
𝒩 (Hautus lemma). (C, A) is detectable iff none of them has |λ| ≥ 1.

The verdict must not depend on units: a change of state units x → Dx
(A → DAD⁻¹, C → CD⁻¹) or of output units (C_i → s_i C_i) changes no mode's
observability. So the pair is balanced first (:func:`balanced`), and each rank
decision is relative to the scale of its own test: ker C to that of C, the
A-invariance of a subspace to that of A.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import null_space

from dse_engine.model.matrices import Matrix

BALANCING_SWEEPS = 64  # each halves the log-scale spread of an Osborne/Ruiz sweep; 2^64 is far past 10^±12


def _power_of_two(factor: np.ndarray) -> np.ndarray:
    """``factor`` rounded to the nearest power of 2, so that scaling by it is exact in floating point."""
    return np.exp2(np.round(np.log2(factor)))


def balanced(A: Matrix, C: Matrix) -> tuple[Matrix, Matrix]:
    """(T⁻¹AT, E⁻¹CT) with diagonal T (states) and E (outputs) of powers of 2 that even out the entries.

    Output rows are scaled to largest entry 1; each state so that the largest off-diagonal entry of its row
    of A matches the largest of its column of [A; C] (Osborne's balancing with C's columns counted), or, for a
    state whose row of A has none (a decoupled or upstream state), so that its column's largest entry is 1.
    The pair is a change of units of (C, A), so every mode keeps its observability; what changes is that
    entries made large or small by the choice of units no longer decide a rank.
    """
    A = np.array(A, dtype=float)
    C = np.array(C, dtype=float)
    n = A.shape[0]
    off = np.abs(A - np.diag(np.diag(A)))
    for _ in range(BALANCING_SWEEPS):
        if C.shape[0]:
            peaks = np.max(np.abs(C), axis=1)
            C[peaks > 0] /= _power_of_two(peaks[peaks > 0])[:, None]
        rows = off.max(axis=1)
        columns = np.maximum(off.max(axis=0), np.max(np.abs(C), axis=0, initial=0.0))
        factor = np.ones(n)
        both = (rows > 0) & (columns > 0)
        factor[both] = np.sqrt(rows[both] / columns[both])
        only_column = (rows == 0) & (columns > 0)
        factor[only_column] = 1 / columns[only_column]
        only_row = (rows > 0) & (columns == 0)
        factor[only_row] = rows[only_row]
        factor = _power_of_two(factor)
        if np.all(factor == 1):
            break
        ratio = factor[None, :] / factor[:, None]
        scaled = A * ratio
        if not np.all(np.isfinite(scaled)):  # entries near the ends of floating point: keep the last finite pair
            break
        A, off, C = scaled, off * ratio, C * factor[None, :]
    return A, C


def unobservable_subspace(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> Matrix:
    """Orthonormal basis (n×r) of the largest A-invariant subspace contained in ker C.

    N_0 = ker C, N_{k+1} = {x ∈ N_k : A x ∈ N_k}; the sequence stops shrinking
    after at most n steps. ker C is decided relative to ``tolerance`` times C's
    largest singular value, whether A·N_k leaves N_k relative to ``tolerance``
    times ‖A‖₂: give a :func:`balanced` pair for a verdict independent of units.
    """
    n = A.shape[0]
    rcond = tolerance * float(np.linalg.norm(A, 2))
    basis = null_space(C, rcond=tolerance) if C.shape[0] and np.any(C) else np.eye(n)
    while basis.shape[1] > 0:
        image = A @ basis
        outside = image - basis @ (basis.T @ image)  # the part of A·N_k that leaves N_k
        size = float(np.linalg.norm(outside, 2))
        if size <= rcond:
            break
        kept = null_space(outside, rcond=rcond / size)
        basis = np.linalg.qr(basis @ kept)[0] if kept.shape[1] else np.zeros((n, 0))
    return basis


def unobservable_modes(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> np.ndarray:
    """The eigenvalues of A that C cannot see (rank [A − λI; C] < n), stable or not, with multiplicity."""
    A, C = balanced(A, C)
    basis = unobservable_subspace(A, C, tolerance)
    if basis.shape[1] == 0:
        return np.zeros(0, dtype=complex)
    return np.linalg.eigvals(basis.T @ A @ basis)


def undetectable_modes(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> list[complex]:
    """Eigenvalues λ of A with |λ| ≥ 1 that C cannot see (rank [A − λI; C] < n).

    These are the modes no linear observer with output C can reconstruct; an
    empty list means (C, A) is detectable. Each distinct mode is listed once,
    largest |λ| first.
    """
    restricted = unobservable_modes(A, C, tolerance)
    unstable = sorted((complex(v) for v in restricted if abs(v) >= 1 - tolerance), key=lambda v: (-abs(v), v.imag))
    distinct: list[complex] = []
    for value in unstable:
        if all(abs(value - seen) > 1e-6 * max(1.0, abs(seen)) for seen in distinct):
            distinct.append(value)
    return distinct


def is_detectable(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> bool:
    """Whether (C, A) is detectable in discrete time."""
    return not undetectable_modes(A, C, tolerance)
