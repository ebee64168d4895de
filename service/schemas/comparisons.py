"""/designs/{id}/comparisons: the engine's comparison options and result, with the design's id."""

from __future__ import annotations

from pydantic import ConfigDict

from dse_engine import ComparisonOptions, ComparisonResult


class ComparisonRequest(ComparisonOptions):
    """Estimators run on identical noise draws: ``design``, ``centralized_kalman``, ``local_kalman``,
    ``kalman_consensus`` and ``design:<id>`` for another stored design of the same problem."""

    model_config = ConfigDict(extra="forbid")


class Comparison(ComparisonResult):
    design_id: int
