"""Size limits: :class:`ProblemLimits`, what building or parsing a problem checks, and the base that the
design's routing limits (:class:`dse_engine.synthesis.ladder.DesignLimits`) share with it."""

from __future__ import annotations

import sys
from dataclasses import dataclass, fields
from typing import Self


class SizeLimits:
    """A frozen dataclass of integer limits; :meth:`unbounded` is the one "no limit" of each kind."""

    @classmethod
    def unbounded(cls) -> Self:
        """Every limit at ``sys.maxsize``: the shape checks alone (a stored document, already accepted)."""
        return cls(**{limit.name: sys.maxsize for limit in fields(cls)})  # type: ignore[arg-type]


@dataclass(frozen=True)
class ProblemLimits(SizeLimits):
    """Size limits checked while a problem is built; the service sets its own."""

    max_states: int = 100
    max_nodes: int = 100
    # N·n_x, the side of Q: the factor-width path designs and verifies N·n_x = 1000 in minutes and about 1 GB.
    max_stacked_states: int = 1000
    max_inputs: int = 100
    max_outputs_per_node: int = 100
    max_edges: int = 5_000
