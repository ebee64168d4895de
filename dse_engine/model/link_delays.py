"""link_delay: how late each edge delivers its messages, fixed steps (:mod:`dse_engine.checks.delays`) or random
delays (:mod:`dse_engine.checks.random_delays`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dse_engine.errors import FieldError
from dse_engine.model.options import RandomDelaySpec

MAX_DELAY = 20  # steps; a larger delay is refused by name (the delayed error system grows with it)
# augmented states up to which random delays are analysed: each product with their second-moment map costs size³,
# and its radius and certificate take hundreds to thousands (6–13 s at 114 states, 84–114 s at 240 measured)
MAX_RANDOM_DELAY_STATES = 128

DelayLaw = tuple[float, ...]  # the probabilities of 0, 1, …, D steps late


def delay_laws(
    value: int | RandomDelaySpec | Mapping[str, int | RandomDelaySpec],
    node_ids: Sequence[str],
    edges: Sequence[tuple[int, int]],
    errors: list[FieldError],
    field: str = "link_delay",
) -> tuple[DelayLaw, ...]:
    """A link_delay (d steps or random delays for every edge, or either per edge '<source>-><target>'; edges not
    listed: 0) as one law per edge of ``edges``, a fixed delay d being the law with p_d = 1; violations appended to
    ``errors`` under ``field`` or ``field['<source>-><target>']``."""
    laws: list[DelayLaw] = [(1.0,)] * len(edges)

    def law(d: object, name: str) -> DelayLaw | None:
        if isinstance(d, RandomDelaySpec):
            drawn = d.law()
            if len(drawn) - 1 > MAX_DELAY:
                message = f"{name}.probabilities gives {len(drawn) - 1} steps; a delay must be at most {MAX_DELAY}"
                errors.append(FieldError(f"{name}.probabilities", message))
                return None
            return drawn
        if isinstance(d, bool) or not isinstance(d, int | np.integer) or not 0 <= d <= MAX_DELAY:
            errors.append(
                FieldError(name, f"{name} is {d!r}; a delay must be a whole number of steps in 0…{MAX_DELAY}")
            )
            return None
        return (0.0,) * int(d) + (1.0,)

    if not isinstance(value, Mapping):
        every = law(value, field)
        return tuple(laws) if every is None else (every,) * len(edges)
    index = {f"{node_ids[s]}->{node_ids[t]}": k for k, (s, t) in enumerate(edges)}
    for key, d in value.items():
        name = f"{field}['{key}']"
        if key not in index:
            errors.append(FieldError(name, f"{name}: '{key}' is not an edge '<source>-><target>' of the graph"))
        elif (edge := law(d, name)) is not None:
            laws[index[key]] = edge
    return tuple(laws)


def fixed_delays(laws: Sequence[DelayLaw]) -> tuple[int, ...] | None:
    """The steps of each edge where every law is a fixed delay; None where some delay is random."""
    if any(sum(p > 0 for p in law) > 1 for law in laws):
        return None
    return tuple(len(law) - 1 for law in laws)
