"""Size limits: :class:`ProblemLimits`, what building or parsing a problem checks, and the base that the
design's routing limits (:class:`dse_engine.synthesis.ladder.DesignLimits`) share with it."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, fields
from typing import Self


def machine_memory_mb() -> int:
    """The machine's physical memory in MB (4096 where the platform does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2**20)
    except (ValueError, OSError, AttributeError):
        return 4096


# What one design may use by default from a notebook or the command line: half the machine (the service sets a
# share per worker, DSE_WORKER_MEMORY_MB).
DEFAULT_MEMORY_BUDGET_MB = machine_memory_mb() // 2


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
    # N·n_x, the side of Q. Dense m×m work (the verification, the blue start, the descent) takes minutes at 4000;
    # which programs fit is the plan's business (its estimates against DesignLimits.memory_budget_mb, refusals):
    # the factor-width path designs N·n_x = 1000 in minutes and about 1 GB, the blue start 20 × 40 in seconds.
    max_stacked_states: int = 4000
    max_inputs: int = 100
    max_outputs_per_node: int = 100
    max_edges: int = 5_000
