"""Gains go through the database bit for bit: float64 bytes, not decimal text."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from service_problems import quick

from dse_engine import DesignLimits, Gains, ProblemDocument, parse_problem
from service.db.database import Database
from service.db.types import utc_now
from service.store.gains import gain_rows
from service.store.repository import DesignStore

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL


def awkward_values(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Random float64 sprinkled with values decimal text often gets wrong."""
    values = rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300, size=shape)
    special = [1 / 3, -0.0, 5e-324, np.nextafter(1.0, 2.0), 2.0**-1074 * 3, 1.7976931348623157e308]
    flat = values.reshape(-1)
    flat[: len(special)] = special[: flat.size]
    return values


def test_gains_round_trip_bit_exact(database: Database) -> None:
    document = {
        **quick(),
        "system": {"A": [[1.2, 0.1], [0.0, 0.9]]},
        "nodes": [{"id": "1", "C": [[1.0, 0.0]]}, {"id": "relay", "C": []}],
        "edges": [{"source": "1", "target": "relay"}, {"source": "relay", "target": "1"}],
    }
    problem = parse_problem(document)
    rng = np.random.default_rng(7)
    gains = Gains(
        W=awkward_values(rng, (2, 2)),
        L=(awkward_values(rng, (2, 1)), np.zeros((2, 0))),
        M=(awkward_values(rng, (2, 2)), awkward_values(rng, (2, 2))),
    )
    designs = DesignStore(database)
    design = designs.submit(ProblemDocument.model_validate(document), None, utc_now(), limits=DesignLimits()).design
    with database.writing() as session:
        session.add_all(gain_rows(design.id, problem, gains))
    loaded = designs.gains(design, problem)

    pairs = [(gains.W, loaded.W), *zip(gains.L, loaded.L, strict=True)]
    pairs += list(zip(gains.M, loaded.M, strict=True))
    for original, back in pairs:
        assert back.shape == original.shape and back.dtype == np.float64
        assert back.tobytes() == original.tobytes()
    assert struct.pack("<d", loaded.W.reshape(-1)[1]) == struct.pack("<d", -0.0)
