"""The one place where user-supplied matrices are turned into float arrays.

Every check says which matrix is wrong and how, so that numpy's own broadcasting
errors never reach a user (compare ``_check_shape`` in python-control).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dse_engine.errors import FieldError

Matrix = NDArray[np.float64]
MatrixRows = list[list[float]]  # a matrix in JSON: a list of rows

# The largest magnitude of a plant's entries: the design squares them (A², AᵀPA, the Gramians of its rank tests),
# and 10^150 squared is 10^300, near the end of floating point (1.8·10^308).
MAX_ENTRY = 1e150


def count(number: int, singular: str, plural: str | None = None) -> str:
    """``count(1, 'row')`` → '1 row'; ``count(2, 'entry', 'entries')`` → '2 entries'."""
    return f"{number} {singular if number == 1 else plural or singular + 's'}"


def _to_array(value: ArrayLike, name: str, errors: list[FieldError]) -> np.ndarray | None:
    """numpy conversion that reports ragged or non-numeric input instead of raising."""
    if isinstance(value, Sequence) and not isinstance(value, str) and value:
        lengths = [len(row) if isinstance(row, Sequence) and not isinstance(row, str) else None for row in value]
        if all(length is not None for length in lengths) and len(set(lengths)) > 1:
            bad = next(i for i, length in enumerate(lengths) if length != lengths[0])
            errors.append(
                FieldError(
                    name,
                    f"{name} is ragged: row {bad} has {count(lengths[bad], 'entry', 'entries')}"
                    f" but row 0 has {lengths[0]}",
                )
            )
            return None
    try:
        return np.array(value, dtype=np.float64)  # own copy: callers may keep theirs
    except (TypeError, ValueError):
        errors.append(FieldError(name, f"{name} must contain only numbers"))
        return None


def as_matrix(
    value: ArrayLike,
    name: str,
    errors: list[FieldError],
    *,
    columns: int | None = None,
    rows: int | None = None,
    columns_reason: str = "",
) -> Matrix | None:
    """Convert ``value`` to a 2-D float64 array, appending problems to ``errors``.

    ``[]`` is a matrix with no rows (a relay node without a sensor); its column
    count is then ``columns``. Returns ``None`` when the value cannot be used.
    """
    array = _to_array(value, name, errors)
    if array is None:
        return None
    if array.ndim == 1 and array.size == 0:
        array = np.zeros((0, columns or 0))
    if array.ndim != 2:
        errors.append(FieldError(name, f"{name} must be a matrix (a list of rows), got {array.ndim}-D"))
        return None
    if not np.all(np.isfinite(array)):
        r, c = np.argwhere(~np.isfinite(array))[0]
        errors.append(FieldError(name, f"{name}[{r}][{c}] is {array[r, c]}; entries must be finite"))
        return None
    if rows is not None and array.shape[0] != rows:
        errors.append(FieldError(name, f"{name} has {count(array.shape[0], 'row')}, expected {rows}"))
        return None
    if array.shape[0] == 0 and columns is not None:
        return np.zeros((0, columns))
    if columns is not None and array.shape[1] != columns:
        reason = columns_reason or f"{columns} expected"
        errors.append(FieldError(name, f"{name} has {count(array.shape[1], 'column')} but {reason}"))
        return None
    return array


def check_magnitude(matrix: Matrix, name: str, errors: list[FieldError]) -> bool:
    """Whether every entry of ``matrix`` is at most :data:`MAX_ENTRY` in magnitude; if not, why, in ``errors``."""
    if matrix.size == 0 or np.max(np.abs(matrix)) <= MAX_ENTRY:
        return True
    r, c = np.unravel_index(np.argmax(np.abs(matrix)), matrix.shape)
    errors.append(
        FieldError(
            name,
            f"{name}[{r}][{c}] is {matrix[r, c]:.6g}; entries must be at most {MAX_ENTRY:.0e} in magnitude:"
            " beyond that the products the design and the detectability tests form (A², AᵀPA, CᵀC) overflow in"
            " floating point, so no verdict on this plant could be trusted",
        )
    )
    return False


def as_vector(value: ArrayLike, name: str, length: int, errors: list[FieldError]) -> np.ndarray | None:
    """A 1-D float vector of exactly ``length`` finite entries."""
    array = _to_array(value, name, errors)
    if array is None:
        return None
    if array.ndim != 1 or array.shape[0] != length:
        errors.append(FieldError(name, f"{name} must be a list of {count(length, 'number')}, got shape {array.shape}"))
        return None
    if not np.all(np.isfinite(array)):
        errors.append(FieldError(name, f"{name} has non-finite entries; entries must be finite"))
        return None
    return array
