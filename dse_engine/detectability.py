"""Detectability of (C, A) for discrete-time systems, by the PBH rank test.

(C, A) is detectable when every eigenvalue λ of A with |λ| ≥ 1 is observable,
i.e. rank [A − λI; C] = n. Rank is decided numerically: the smallest singular
value of the stacked matrix is compared with ``tolerance`` times its scale.
"""

from __future__ import annotations

import numpy as np

from dse_engine.matrices import Matrix


def _distinct(eigenvalues: np.ndarray, tolerance: float) -> list[complex]:
    distinct: list[complex] = []
    for value in eigenvalues:
        if all(abs(value - seen) > tolerance * max(1.0, abs(seen)) for seen in distinct):
            distinct.append(complex(value))
    return distinct


def unstable_eigenvalues(A: Matrix, tolerance: float = 1e-9) -> list[complex]:
    """Distinct eigenvalues of ``A`` on or outside the unit circle (|λ| ≥ 1 − tolerance)."""
    eigenvalues = np.linalg.eigvals(A)
    return _distinct(eigenvalues[np.abs(eigenvalues) >= 1 - tolerance], 1e-6)


def undetectable_modes(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> list[complex]:
    """Eigenvalues λ of ``A`` with |λ| ≥ 1 for which rank [A − λI; C] < n.

    These are the modes no linear observer with output ``C`` can reconstruct;
    an empty list means (C, A) is detectable.
    """
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(np.vstack([A, C]), 2))) if C.size else max(1.0, float(np.linalg.norm(A, 2)))
    modes = []
    for value in unstable_eigenvalues(A, tolerance):
        pencil = np.vstack([A - value * np.eye(n), C.astype(complex)])
        smallest = np.linalg.svd(pencil, compute_uv=False)[-1] if pencil.shape[0] >= n else 0.0
        if smallest <= tolerance * scale:
            modes.append(value)
    return modes


def is_detectable(A: Matrix, C: Matrix, tolerance: float = 1e-9) -> bool:
    """PBH test: whether (C, A) is detectable in discrete time."""
    return not undetectable_modes(A, C, tolerance)
