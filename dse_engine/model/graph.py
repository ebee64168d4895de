"""Properties of the communication digraph used by the paper's assumptions.

An edge (source, target) means ``target`` receives ``source``'s estimate.
Nodes are indices 0..N-1.
"""

from __future__ import annotations

from collections.abc import Sequence

import networkx as nx

Edge = tuple[int, int]


def digraph(n_nodes: int, edges: Sequence[Edge]) -> nx.DiGraph:
    graph = nx.DiGraph()
    graph.add_nodes_from(range(n_nodes))
    graph.add_edges_from(edges)
    return graph


def is_strongly_connected(n_nodes: int, edges: Sequence[Edge]) -> bool:
    """Every node can reach every other along directed edges (a single node is)."""
    return nx.is_strongly_connected(digraph(n_nodes, edges))


def redundant_edges(n_nodes: int, edges: Sequence[Edge]) -> list[Edge]:
    """Edges whose removal leaves a strongly connected graph strongly connected."""
    graph = digraph(n_nodes, edges)
    redundant = []
    for edge in edges:
        graph.remove_edge(*edge)
        if nx.is_strongly_connected(graph):
            redundant.append(edge)
        graph.add_edge(*edge)
    return redundant


def is_minimal_strong_digraph(n_nodes: int, edges: Sequence[Edge]) -> bool:
    """Assumption 3: strongly connected, and removing any one edge breaks that."""
    return is_strongly_connected(n_nodes, edges) and not redundant_edges(n_nodes, edges)


def source_components(n_nodes: int, edges: Sequence[Edge]) -> list[list[int]]:
    """Strongly connected components that receive no edge from outside themselves.

    Every node is reached from at least one of them; their nodes hear from no
    one else, so they must reconstruct the state on their own.
    """
    graph = digraph(n_nodes, edges)
    condensed = nx.condensation(graph)
    components = [sorted(condensed.nodes[c]["members"]) for c in condensed.nodes if condensed.in_degree(c) == 0]
    return sorted(components)
