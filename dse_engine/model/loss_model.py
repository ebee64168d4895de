"""How messages are lost: one two-state Markov chain per edge (Gilbert–Elliott), independent loss its special case.

Edge k is good or bad in each step; its message is lost while it is bad. Good → bad with probability
a = ``p_fail``, bad → good with probability b = ``p_recover``. In the long run the edge is bad a fraction
a/(a + b) of the steps (the mean loss) and a bad spell lasts 1/b steps on average (the mean burst). With
a + b = 1 the next state does not depend on this one: independent loss with probability p = a, the model of
``link_loss`` given as a number. Every chain starts in its stationary distribution (bad with probability
a/(a + b)), so the loss is stationary from step 0, and the edges' chains are independent of each other.

:class:`EdgeChains` holds the chains of a problem's edges; :mod:`dse_engine.checks.markov_loss` analyses the
error system they drive, :mod:`dse_engine.simulation.draws` samples them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from dse_engine.errors import FieldError
from dse_engine.model.matrices import Matrix
from dse_engine.model.options import GilbertElliottSpec, LinkLossSpec

MEMORYLESS_TOLERANCE = 1e-12  # |a + b − 1| below this: the chain has no memory (independent loss)


@dataclass(frozen=True)
class GilbertElliott:
    """One edge's chain: good → bad with probability ``p_fail``, bad → good with ``p_recover`` per step."""

    p_fail: float
    p_recover: float

    @classmethod
    def independent(cls, p: float) -> GilbertElliott:
        """Loss with probability p independently in every step: a = p, b = 1 − p."""
        return cls(p, 1.0 - p)

    @classmethod
    def from_means(cls, mean_loss: float, mean_burst: float) -> GilbertElliott:
        """The chain with mean loss m = a/(a + b) and mean burst L = 1/b: b = 1/L, a = m·b/(1 − m)."""
        p_recover = 1.0 / mean_burst
        return cls(mean_loss * p_recover / (1.0 - mean_loss), p_recover)

    @classmethod
    def of(cls, spec: GilbertElliottSpec) -> GilbertElliott:
        if spec.p_fail is not None:
            return cls(spec.p_fail, spec.p_recover)
        return cls.from_means(spec.mean_loss, spec.mean_burst)

    @property
    def mean_loss(self) -> float:
        """The stationary probability of being bad, a/(a + b)."""
        return self.p_fail / (self.p_fail + self.p_recover) if self.p_fail > 0 else 0.0

    @property
    def mean_burst(self) -> float:
        """The mean length of a bad spell, 1/b."""
        return 1.0 / self.p_recover


@dataclass(frozen=True, eq=False)
class EdgeChains:
    """The loss chains of a problem's edges, one entry per edge of ``problem.edges``."""

    p_fail: Matrix  # (E,) a_k
    p_recover: Matrix  # (E,) b_k
    mean_loss: Matrix  # (E,) a_k/(a_k + b_k); a number's p exactly, as the independent figures use it

    @classmethod
    def independent(cls, loss: Matrix) -> EdgeChains:
        loss = np.asarray(loss, dtype=float)
        return cls(loss.copy(), 1.0 - loss, loss.copy())

    @classmethod
    def uniform(cls, edges: int, chain: GilbertElliott) -> EdgeChains:
        """The same chain on every one of ``edges`` edges."""
        full = np.full(edges, 1.0)
        return cls(chain.p_fail * full, chain.p_recover * full, chain.mean_loss * full)

    @cached_property
    def lossy(self) -> np.ndarray:
        """Edges that ever lose a message."""
        return self.mean_loss > 0

    @cached_property
    def bursty(self) -> np.ndarray:
        """Edges whose loss has memory (a + b ≠ 1): the ones the Markov analysis gives a mode axis."""
        return self.lossy & (np.abs(self.p_fail + self.p_recover - 1.0) > MEMORYLESS_TOLERANCE)

    @property
    def has_memory(self) -> bool:
        return bool(self.bursty.any())

    def stationary(self) -> Matrix:
        """(E, 2): each chain's stationary probabilities of (good, bad)."""
        return np.column_stack([1.0 - self.mean_loss, self.mean_loss])

    def transitions(self) -> Matrix:
        """(E, 2, 2): P_k[s, s'] = Pr(state s' next | state s now), 0 good, 1 bad."""
        a, b = self.p_fail, self.p_recover
        return np.stack([np.column_stack([1 - a, a]), np.column_stack([b, 1 - b])], axis=1)

    def loss_after(self, lost: np.ndarray) -> Matrix:
        """The probability of losing the next message given whether this one was lost (per edge, broadcast):
        1 − b after a loss, a after a delivery. With a + b = 1 both are p, as for independent loss."""
        return np.where(lost, 1.0 - self.p_recover, self.p_fail)

    def stays_lost(self) -> Matrix:
        """(E,): the probability that an edge that is bad now is bad in the next step too, 1 − b (0 for an edge
        that never loses a message); for independent loss p."""
        return np.where(self.lossy, 1.0 - self.p_recover, 0.0)

    def describe(self) -> str:
        """The model in words, for the notes that say which model a figure is for."""
        if not self.has_memory:
            return "independent loss"
        return "Gilbert–Elliott (bursty) loss"


def edge_chains(
    value: LinkLossSpec,
    node_ids: Sequence[str],
    edges: Sequence[tuple[int, int]],
    errors: list[FieldError],
    field: str,
) -> EdgeChains:
    """A link_loss (a probability or a chain for every edge, or {'<source>-><target>': either}; edges not listed
    lose nothing) as one chain per edge of ``edges``; violations appended to ``errors`` under ``field`` or
    ``field['<source>-><target>']``. A chain's own fields are checked by :class:`GilbertElliottSpec`."""
    E = len(edges)
    p_fail, p_recover, mean = np.zeros(E), np.ones(E), np.zeros(E)

    def put(spec: float | dict | GilbertElliottSpec, name: str, where: slice | int) -> None:
        if isinstance(spec, dict):  # an option set without validation (model_copy): its fields are checked here
            spec = GilbertElliottSpec.model_validate(spec)
        if isinstance(spec, GilbertElliottSpec):
            chain = GilbertElliott.of(spec)
            p_fail[where], p_recover[where], mean[where] = chain.p_fail, chain.p_recover, chain.mean_loss
            return
        p = float(spec)
        if not (np.isfinite(p) and 0 <= p < 1):
            errors.append(FieldError(name, f"{name} is {p}; a loss probability must be in [0, 1)"))
            return
        p_fail[where], p_recover[where], mean[where] = p, 1.0 - p, p

    if not isinstance(value, dict) or "model" in value:
        put(value, field, slice(None))
    else:
        index = {f"{node_ids[s]}->{node_ids[t]}": k for k, (s, t) in enumerate(edges)}
        for key, spec in value.items():
            name = f"{field}['{key}']"
            if key not in index:
                errors.append(FieldError(name, f"{name}: '{key}' is not an edge '<source>-><target>' of the graph"))
            else:
                put(spec, name, index[key])
    return EdgeChains(p_fail, p_recover, mean)
