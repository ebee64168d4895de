"""The one bisection on the decay rate λ, shared by the block-diagonal and the factor-width searches.

SᵀQS ⪯ λ²Q with a block-diagonal Q is an SDP for fixed λ whose feasible set shrinks as λ falls, so
the smallest certified λ is found by bisection between a floor (no design does better: the plant's
jointly unobservable modes, :func:`dse_engine.checks.performance.rate_floor`) and the best λ certified
so far. A probe at λ reports the rate its verified answer certifies, which may be below λ (a Q whose own
rate, recomputed from Q and the gains, is smaller) and so tightens the bracket for free.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Probe:
    """What one solve at a rate showed."""

    certified: float | None  # the rate its verified answer certifies; None when it certifies none
    answered: bool  # the solver answered (a usable point or a proof of infeasibility), rather than failing


def improves(certified: float | None, incumbent: float) -> bool:
    """Whether a certified rate counts as progress on ``incumbent``: smaller by 10⁻³."""
    return certified is not None and certified < incumbent * (1 - 1e-3)


def bisect(
    probe: Callable[[float], Probe],
    floor: float,
    incumbent: float,
    tolerance: float,
    max_steps: int,
    should_stop: Callable[[], bool],
) -> float:
    """Lower the certified rate ``incumbent`` by bisection on [floor, incumbent]; return the best certified.

    Stops once the bracket is within ``tolerance``·incumbent, after ``max_steps`` probes, or when asked.
    A midpoint whose probe does not improve the certificate by 10⁻³ raises the floor: success is a
    better certificate, even one a little above the midpoint (an inaccurate solve), since raising the
    floor to the midpoint then would close the bracket on a rate that is in fact feasible. Two
    unanswered probes in a row end the search: near the boundary of the feasible set the wanted Q
    degenerates, and more solves rarely help.
    """
    low, failures = floor, 0
    for _ in range(max_steps):
        if incumbent - low <= tolerance * incumbent or should_stop():
            break
        rate = (low + incumbent) / 2
        step = probe(rate)
        improved = improves(step.certified, incumbent)
        if step.certified is not None:
            incumbent = min(incumbent, step.certified)  # any improvement moves the top of the bracket
        if improved:
            failures = 0
            continue
        low = rate
        failures = 0 if step.answered else failures + 1
        if failures >= 2:
            break
    return incumbent
