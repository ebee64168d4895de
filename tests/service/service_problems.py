"""Problem documents for the service tests: small enough to design in well under a second."""

from __future__ import annotations

from typing import Any


def quick(a: float = 1.2) -> dict[str, Any]:
    """A scalar unstable plant seen by two nodes that talk both ways: feasible in one iteration."""
    return {
        "system": {"A": [[a]]},
        "nodes": [{"id": "1", "C": [[1.0]]}, {"id": "2", "C": [[0.5]]}],
        "edges": [{"source": "1", "target": "2"}, {"source": "2", "target": "1"}],
    }


def stubborn(max_iterations: int) -> dict[str, Any]:
    """Two nodes measuring the same output of a plant with eigenvalues near −4.3.

    From the paper's LMI start the CCL iteration stalls (‖QP − I‖ stays near 25), so
    Algorithm 1 runs all ``max_iterations`` cheap iterations and ends ``not_found``: the
    tests' way to keep a worker busy for a while. (The block-diagonal start would solve
    it at once.) If the engine learns to solve it from this start too, the tests that
    need a running design say so when they time out.
    """
    return {
        "system": {"A": [[-4.1, -1.6], [0.1, -4.6]]},
        "nodes": [{"id": "a", "C": [[0.0, 1.0]]}, {"id": "b", "C": [[0.0, 1.0]]}],
        "edges": [{"source": "a", "target": "b"}, {"source": "b", "target": "a"}],
        "options": {"max_iterations": max_iterations, "start": "lmi"},
    }


# Long enough that a test always finds it running; tests cancel it or stop the server.
ENDLESS = stubborn(10_000)  # the most options.max_iterations allows
