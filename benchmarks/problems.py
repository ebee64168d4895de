"""Scalable benchmark problems: N sensor nodes watching an n-state plant.

The plant has a random orthogonal basis and eigenvalues spread over (−1.5, 1.5] with
at least one outside the unit circle; node i measures the modal coordinate
i mod n, so the network is jointly detectable once N ≥ n and, for N = n,
marginally so (every node is needed), as in the paper's example.

Graphs:
- ``ring_problem``: the ring i → i+1 plus one chord, so the graph is strongly
  connected but not minimal;
- ``random_problem``: a ring through the nodes in a random order (so strongly
  connected) plus random extra edges, about ``extra`` per node.
"""

from __future__ import annotations

import numpy as np

from dse_engine import DesignOptions, Limits, Problem

# Benchmarks go past the service's size settings on purpose.
LIMITS = Limits(max_nodes=1_000, max_stacked_states=10_000)


def _plant(n_states: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    eigenvalues = rng.uniform(-1.5, 1.5, n_states)
    eigenvalues[0] = 1.5  # at least one unstable mode
    basis, _ = np.linalg.qr(rng.standard_normal((n_states, n_states)))
    return basis @ np.diag(eigenvalues) @ basis.T, basis


def ring_problem(n_nodes: int, n_states: int, seed: int = 0, options: DesignOptions | None = None) -> Problem:
    rng = np.random.default_rng(seed)
    A, basis = _plant(n_states, rng)
    C = [basis[:, [i % n_states]].T for i in range(n_nodes)]
    ids = [str(i + 1) for i in range(n_nodes)]
    edges = [(ids[i], ids[(i + 1) % n_nodes]) for i in range(n_nodes)] if n_nodes > 1 else []
    if n_nodes > 3:
        edges.append((ids[1], ids[3]))
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


def random_problem(
    n_nodes: int, n_states: int, seed: int = 0, extra: float = 0.5, options: DesignOptions | None = None
) -> Problem:
    rng = np.random.default_rng(seed)
    A, basis = _plant(n_states, rng)
    C = [basis[:, [i % n_states]].T for i in range(n_nodes)]
    ids = [str(i + 1) for i in range(n_nodes)]
    order = rng.permutation(n_nodes)
    edges = {(int(order[k]), int(order[(k + 1) % n_nodes])) for k in range(n_nodes)} if n_nodes > 1 else set()
    wanted = len(edges) + round(extra * n_nodes)
    while n_nodes > 2 and len(edges) < min(wanted, n_nodes * (n_nodes - 1)):
        source, target = (int(v) for v in rng.choice(n_nodes, 2, replace=False))
        edges.add((source, target))
    return Problem.build(
        A, C, [(ids[s], ids[t]) for s, t in sorted(edges)], node_ids=ids, options=options, limits=LIMITS
    )
