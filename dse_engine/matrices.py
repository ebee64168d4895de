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


def _plural(count: int, word: str) -> str:
    return f"{count} {word}" if count == 1 else f"{count} {word}s"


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

    ``[]`` is accepted as a matrix with no rows (a relay node without a sensor);
    its column count is then taken from ``columns``. Returns ``None`` when the
    value cannot be used at all.
    """
    if isinstance(value, np.ndarray):
        array = value
    else:
        if isinstance(value, Sequence) and not isinstance(value, str):
            if len(value) == 0:
                return np.zeros((0, columns or 0))
            lengths = [len(row) if isinstance(row, Sequence) else None for row in value]
            if any(length is None for length in lengths):
                errors.append(FieldError(name, f"{name} must be a list of rows (a list of lists)"))
                return None
            if len(set(lengths)) > 1:
                bad = next(i for i, length in enumerate(lengths) if length != lengths[0])
                errors.append(
                    FieldError(
                        name,
                        f"{name} is ragged: row {bad} has {_plural(lengths[bad], 'entry')}"
                        f" but row 0 has {lengths[0]}",
                    )
                )
                return None
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            errors.append(FieldError(name, f"{name} must contain only numbers"))
            return None
    if array.ndim == 1 and array.size == 0:
        array = np.zeros((0, columns or 0))
    if array.ndim != 2:
        errors.append(FieldError(name, f"{name} must be a matrix (2-D), got {array.ndim}-D"))
        return None
    array = np.array(array, dtype=np.float64)  # own copy: callers may keep theirs
    if not np.all(np.isfinite(array)):
        r, c = np.argwhere(~np.isfinite(array))[0]
        errors.append(FieldError(name, f"{name}[{r}][{c}] is {array[r, c]}; entries must be finite"))
        return None
    if columns is not None and array.shape[1] != columns and array.shape[0] > 0:
        errors.append(
            FieldError(
                name,
                f"{name} has {_plural(array.shape[1], 'column')} but {columns_reason or f'{columns} expected'}",
            )
        )
        return None
    if rows is not None and array.shape[0] != rows:
        errors.append(FieldError(name, f"{name} has {_plural(array.shape[0], 'row')}, expected {rows}"))
        return None
    if array.shape[0] == 0:
        array = np.zeros((0, columns if columns is not None else array.shape[1]))
    return array
