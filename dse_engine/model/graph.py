"""Properties of the communication digraph used by the paper's assumptions.

An edge (source, target) means ``target`` receives ``source``'s estimate.
Nodes are indices 0..N-1. The graph algorithms are scipy's (:mod:`scipy.sparse.csgraph`), which the
solver stack loads anyway; networkx would cost every design a tenth of a second of imports.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components, shortest_path

Edge = tuple[int, int]


def adjacency(n_nodes: int, edges: Sequence[Edge], weights: Sequence[float] | None = None) -> csr_array:
    """The N×N adjacency matrix: a 1 (or the edge's weight) at (source, target) for each edge."""
    sources, targets = (np.array(ends, dtype=np.int64) for ends in zip(*edges, strict=True)) if edges else ([], [])
    values = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=float)
    return csr_array((values, (sources, targets)), shape=(n_nodes, n_nodes))


def _strong_components(n_nodes: int, edges: Sequence[Edge]) -> tuple[int, np.ndarray]:
    """How many strongly connected components there are, and each node's component."""
    return connected_components(adjacency(n_nodes, edges), directed=True, connection="strong")


def is_strongly_connected(n_nodes: int, edges: Sequence[Edge]) -> bool:
    """Every node can reach every other along directed edges (a single node is)."""
    return _strong_components(n_nodes, edges)[0] == 1


def redundant_edges(n_nodes: int, edges: Sequence[Edge]) -> list[Edge]:
    """Edges whose removal leaves a strongly connected graph strongly connected."""
    return [edge for k, edge in enumerate(edges) if is_strongly_connected(n_nodes, [*edges[:k], *edges[k + 1 :]])]


def is_minimal_strong_digraph(n_nodes: int, edges: Sequence[Edge]) -> bool:
    """Assumption 3: strongly connected, and removing any one edge breaks that."""
    return is_strongly_connected(n_nodes, edges) and not redundant_edges(n_nodes, edges)


def source_components(n_nodes: int, edges: Sequence[Edge]) -> list[list[int]]:
    """Strongly connected components that receive no edge from outside themselves.

    Every node is reached from at least one of them; their nodes hear from no
    one else, so they must reconstruct the state on their own.
    """
    count, component = _strong_components(n_nodes, edges)
    entered = {component[target] for source, target in edges if component[source] != component[target]}
    members = [np.flatnonzero(component == c).tolist() for c in range(count) if c not in entered]
    return sorted(members)


def hop_distances(n_nodes: int, edges: Sequence[Edge], steps: Sequence[int] | None = None) -> list[dict[int, int]]:
    """For each node i, {j: d(j, i)} over the nodes j that reach i along directed edges (i itself at 0).

    ``steps``: what each edge counts (1 + its delay for late messages); one each by default.
    """
    graph = adjacency(n_nodes, edges, steps)
    distances = shortest_path(graph, directed=True, unweighted=steps is None)  # [j, i] = d(j, i)
    reaches = np.isfinite(distances)
    return [{j: int(distances[j, i]) for j in np.flatnonzero(reaches[:, i]).tolist()} for i in range(n_nodes)]
