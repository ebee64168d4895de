"""options.link_delay: how many steps late each edge delivers its messages (:mod:`dse_engine.checks.delays`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dse_engine.errors import FieldError

MAX_DELAY = 20  # steps; a larger delay is refused by name (the delayed error system grows with it)


def link_delays(
    value: int | Mapping[str, int],
    node_ids: Sequence[str],
    edges: Sequence[tuple[int, int]],
    errors: list[FieldError],
    field: str = "options.link_delay",
) -> tuple[int, ...]:
    """A link_delay (d steps for every edge, or {'<source>-><target>': d}; edges not listed: 0) as one delay
    per edge of ``edges``; violations appended to ``errors`` under ``field`` or ``field['<source>-><target>']``."""
    delays = [0] * len(edges)

    def check(d: object, name: str) -> bool:
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or not 0 <= d <= MAX_DELAY:
            errors.append(
                FieldError(name, f"{name} is {d!r}; a delay must be a whole number of steps in 0…{MAX_DELAY}")
            )
            return False
        return True

    if not isinstance(value, Mapping):
        if check(value, field):
            delays = [int(value)] * len(edges)
        return tuple(delays)
    index = {f"{node_ids[s]}->{node_ids[t]}": k for k, (s, t) in enumerate(edges)}
    for key, d in value.items():
        name = f"{field}['{key}']"
        if key not in index:
            errors.append(FieldError(name, f"{name}: '{key}' is not an edge '<source>-><target>' of the graph"))
        elif check(d, name):
            delays[index[key]] = int(d)
    return tuple(delays)
