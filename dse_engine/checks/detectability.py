"""Detectability of (C, A) for discrete-time systems.

(C, A) is detectable when every eigenvalue λ of A with |λ| ≥ 1 is observable:
rank [A − λI; C] = n (the PBH test). Evaluating that rank at computed
eigenvalues is fragile for defective ones (a Jordan block of size k moves its
computed eigenvalues by ε^{1/k}), so the test is done in its equivalent
subspace form: the unobservable subspace 𝒩 — the largest A-invariant subspace
inside ker C — is computed with orthogonal bases and SVD rank decisions, and
the modes that fail the PBH test are exactly the eigenvalues of A restricted to
𝒩 (Hautus lemma). (C, A) is detectable iff none of them has |λ| ≥ 1.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import null_space

from dse_engine.model.matrices import Matrix


def unobservable_subspace(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> Matrix:
    """Orthonormal basis (n×r) of the largest A-invariant subspace contained in ker C.

    N_0 = ker C, N_{k+1} = {x ∈ N_k : A x ∈ N_k}; the sequence stops shrinking
    after at most n steps. Ranks are decided relative to ``tolerance`` times the
    scale of [A; C].
    """
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(np.vstack([A, C]), 2)))
    rcond = tolerance * scale
    basis = null_space(C, rcond=rcond / max(1.0, float(np.linalg.norm(C, 2)))) if C.shape[0] else np.eye(n)
    while basis.shape[1] > 0:
        image = A @ basis
        outside = image - basis @ (basis.T @ image)  # the part of A·N_k that leaves N_k
        if np.linalg.norm(outside, 2) <= rcond:
            break
        kept = null_space(outside, rcond=rcond / np.linalg.norm(outside, 2))
        basis = np.linalg.qr(basis @ kept)[0] if kept.shape[1] else np.zeros((n, 0))
    return basis


def undetectable_modes(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> list[complex]:
    """Eigenvalues λ of A with |λ| ≥ 1 that C cannot see (rank [A − λI; C] < n).

    These are the modes no linear observer with output C can reconstruct; an
    empty list means (C, A) is detectable. Each distinct mode is listed once,
    largest |λ| first.
    """
    basis = unobservable_subspace(A, C, tolerance)
    if basis.shape[1] == 0:
        return []
    restricted = np.linalg.eigvals(basis.T @ A @ basis)
    unstable = sorted((complex(v) for v in restricted if abs(v) >= 1 - tolerance), key=lambda v: (-abs(v), v.imag))
    distinct: list[complex] = []
    for value in unstable:
        if all(abs(value - seen) > 1e-6 * max(1.0, abs(seen)) for seen in distinct):
            distinct.append(value)
    return distinct


def is_detectable(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> bool:
    """Whether (C, A) is detectable in discrete time."""
    return not undetectable_modes(A, C, tolerance)
