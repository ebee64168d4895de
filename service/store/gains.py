"""Gains as rows and back, exactly: one row per matrix, entries as raw little-endian float64."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dse_engine import Gains, Problem
from service.db.models import GainMatrix

FLOAT64 = np.dtype("<f8")


def pack(matrix: np.ndarray) -> bytes:
    return np.ascontiguousarray(matrix, dtype=FLOAT64).tobytes()


def unpack(values: bytes, rows: int, columns: int) -> np.ndarray:
    return np.frombuffer(values, dtype=FLOAT64).reshape(rows, columns).astype(float)


def gain_rows(design_id: int, problem: Problem, gains: Gains) -> list[GainMatrix]:
    """W first, then L_i in node order, then M_ij in edge order."""
    ids = problem.node_ids
    entries: list[tuple[str, str | None, str | None, np.ndarray]] = [("W", None, None, gains.W)]
    entries += [("L", None, node_id, gain) for node_id, gain in zip(ids, gains.L, strict=True)]
    entries += [("M", ids[s], ids[t], gain) for (s, t), gain in zip(problem.edges, gains.M, strict=True)]
    return [
        GainMatrix(
            design_id=design_id,
            position=position,
            kind=kind,
            source=source,
            target=target,
            rows=matrix.shape[0],
            columns=matrix.shape[1],
            values=pack(matrix),
        )
        for position, (kind, source, target, matrix) in enumerate(entries)
    ]


def gains_from_rows(rows: Sequence[GainMatrix], problem: Problem) -> Gains | None:
    """The gains that :func:`gain_rows` stored, bit for bit; None without rows."""
    if not rows:
        return None
    matrices = {(row.kind, row.source, row.target): unpack(row.values, row.rows, row.columns) for row in rows}
    ids = problem.node_ids
    return Gains(
        W=matrices[("W", None, None)],
        L=tuple(matrices[("L", None, node_id)] for node_id in ids),
        M=tuple(matrices[("M", ids[s], ids[t])] for s, t in problem.edges),
    )
