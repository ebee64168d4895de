"""The noise model: process noise on the plant, measurement noise at each node.

    x(t+1) = A x(t) + B u(t) + w(t),      w ~ (0, Σ_w)
    y_i(t) = C_i x(t) + v_i(t),           v_i ~ (0, Σ_i), independent of w and of each other

so the stacked error e = col(x − x̂_i) of eq. (error_dynamics) becomes
e(t+1) = S e(t) + (1⊗I) w(t) + blkdiag(L_i) v(t) (the signs follow from the
observer's L_i (C_i x̂_i − y_i) term and do not change any covariance).

The document form (``options.noise``) gives each covariance as a matrix or as one
number σ², meaning σ²I::

    {"process": 0.01, "measurement": {"1": 0.1, "2": [[0.1, 0], [0, 0.2]]}}

``measurement`` may also be one number for every node. A sensing node that is not
listed has noise-free measurements. Every covariance must be symmetric positive
semidefinite; a violation names its field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag

from dse_engine.errors import FieldError
from dse_engine.model.matrices import Matrix, as_matrix
from dse_engine.model.options import CovarianceSpec, NoiseSpec

SYMMETRY_TOLERANCE = 1e-9  # relative to the largest entry
PSD_TOLERANCE = 1e-12  # λ_min ≥ −PSD_TOLERANCE·max(1, ‖Σ‖)


@dataclass(frozen=True, eq=False)
class Noise:
    """Numeric covariances: ``process`` is n×n, ``measurement[i]`` is p_i×p_i for node i."""

    process: Matrix
    measurement: tuple[Matrix, ...]

    def stacked_measurement(self) -> Matrix:
        """blkdiag(Σ_1, …, Σ_N), the covariance of the stacked measurement noise."""
        return block_diag(*self.measurement)


def _covariance(value: CovarianceSpec, size: int, field: str, errors: list[FieldError]) -> Matrix | None:
    if isinstance(value, int | float):
        if not np.isfinite(value) or value < 0:
            errors.append(FieldError(field, f"{field} is {value}; a variance σ² must be a finite number ≥ 0"))
            return None
        return float(value) * np.eye(size)
    matrix = as_matrix(value, field, errors, rows=size, columns=size, columns_reason=f"it must be {size}×{size}")
    if matrix is None:
        return None
    scale = max(1.0, float(np.max(np.abs(matrix)))) if matrix.size else 1.0
    if matrix.size and np.max(np.abs(matrix - matrix.T)) > SYMMETRY_TOLERANCE * scale:
        r, c = np.unravel_index(np.argmax(np.abs(matrix - matrix.T)), matrix.shape)
        errors.append(
            FieldError(
                field,
                f"{field} is not symmetric: [{r}][{c}] = {matrix[r, c]:.6g} but [{c}][{r}] = {matrix[c, r]:.6g}",
            )
        )
        return None
    matrix = (matrix + matrix.T) / 2
    if matrix.size:
        smallest = float(np.linalg.eigvalsh(matrix)[0])
        if smallest < -PSD_TOLERANCE * scale:
            errors.append(
                FieldError(field, f"{field} is not positive semidefinite: its smallest eigenvalue is {smallest:.6g}")
            )
            return None
    return matrix


def build_noise(
    spec: NoiseSpec,
    n_states: int,
    node_ids: tuple[str, ...],
    outputs: tuple[int, ...],
    errors: list[FieldError],
    field: str = "options.noise",
) -> Noise | None:
    """Check ``spec`` against the problem's sizes; append violations to ``errors``.

    ``outputs[i]`` is p_i, the number of rows of node i's C_i.
    """
    process = _covariance(spec.process, n_states, f"{field}.process", errors)
    measurement: list[Matrix | None] = []
    if isinstance(spec.measurement, dict):
        known = set(node_ids)
        for node_id in spec.measurement:
            if node_id not in known:
                path = f"{field}.measurement.{node_id}"
                errors.append(FieldError(path, f"{field}.measurement names '{node_id}', which is not a node"))
        for node_id, p in zip(node_ids, outputs, strict=True):
            value = spec.measurement.get(node_id, 0.0)
            measurement.append(_covariance(value, p, f"{field}.measurement.{node_id}", errors))
    else:
        for p in outputs:
            measurement.append(_covariance(spec.measurement, p, f"{field}.measurement", errors))
    if process is None or any(sigma is None for sigma in measurement):
        return None
    return Noise(process=process, measurement=tuple(measurement))  # type: ignore[arg-type]
