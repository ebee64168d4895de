"""The communication graph as networkx node-link JSON or as the paper's adjacency matrix 𝒜."""

from __future__ import annotations

import json
from typing import Any

import networkx as nx
import pytest

from dse_engine import (
    ProblemDocument,
    ProblemError,
    ProblemLimits,
    analyze,
    paper_document,
    parse_problem,
    problem_to_document,
)

# The paper's G_b: the ring 1 → 2 → 3 → 4 → 5 → 1 plus the edge 2 → 4 (Fig. 2(b)).
GB_EDGES = [(1, 2), (2, 3), (3, 4), (2, 4), (4, 5), (5, 1)]


def gb_digraph() -> nx.DiGraph:
    graph = nx.DiGraph()
    graph.add_nodes_from(range(1, 6))
    graph.add_edges_from(GB_EDGES)
    return graph


def node_link(graph: nx.DiGraph, key: str) -> dict[str, Any]:
    """``nx.node_link_data(graph)`` with its edge list under ``key``, whichever name this networkx writes."""
    data = json.loads(json.dumps(nx.node_link_data(graph)))  # what a client would send
    edges = data.pop("edges", None) if "edges" in data else data.pop("links")
    data[key] = edges
    return data


def without_edges(document: dict[str, Any], **graph: Any) -> dict[str, Any]:
    copy = {key: value for key, value in document.items() if key != "edges"}
    return {**copy, **graph}


def edge_list_document(edges: list[tuple[Any, Any]]) -> dict[str, Any]:
    document = paper_document("gb")
    document["edges"] = [{"source": str(s), "target": str(t)} for s, t in edges]
    return document


def problem_errors(data: dict[str, Any], limits: ProblemLimits | None = None) -> dict[str, str]:
    with pytest.raises(ProblemError) as raised:
        parse_problem(data, limits)
    return {error.field: error.message for error in raised.value.errors}


def small_document(**graph: Any) -> dict[str, Any]:
    """Three scalar nodes a, b, c, with the graph given by the keyword arguments."""
    return {
        "system": {"A": [[1.1]]},
        "nodes": [{"id": node_id, "C": [[1.0]]} for node_id in ("a", "b", "c")],
        **graph,
    }


def small_graph(links: list[dict[str, Any]], nodes: tuple[Any, ...] = ("a", "b", "c")) -> dict[str, Any]:
    return {"directed": True, "multigraph": False, "graph": {}, "nodes": [{"id": n} for n in nodes], "links": links}


# --- node-link JSON ---------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["links", "edges"])
def test_node_link_json_of_the_papers_gb_gives_the_edge_list_problem(key):
    graph = gb_digraph()
    from_graph = parse_problem(json.dumps(without_edges(paper_document("gb"), graph=node_link(graph, key))))
    # networkx lists edges source by source; the same list as an edge list gives the same edges, in order.
    from_edges = parse_problem(edge_list_document(list(graph.edges)))
    assert from_graph.edges == from_edges.edges
    assert from_graph.node_ids == from_edges.node_ids == ("1", "2", "3", "4", "5")
    assert set(from_graph.edges) == set(parse_problem(paper_document("gb")).edges)
    assert analyze(from_graph).to_dict() == analyze(from_edges).to_dict()


def test_node_link_ids_are_matched_as_text_whatever_their_json_type():
    links = [
        {"source": "a", "target": "b", "weight": 2.5},
        {"source": "b", "target": "c"},
        {"source": "c", "target": "a"},
    ]
    assert parse_problem(small_document(graph=small_graph(links))).edges == ((0, 1), (1, 2), (2, 0))
    numbered = {
        "system": {"A": [[1.1]]},
        "nodes": [{"id": "1", "C": [[1.0]]}, {"id": "2", "C": [[1.0]]}],
        "graph": small_graph([{"source": 1, "target": "2"}, {"source": 2, "target": 1}], nodes=(1, "2")),
    }
    assert parse_problem(numbered).edges == ((0, 1), (1, 0))


def test_a_graph_document_survives_the_services_dump_and_reload():
    document = ProblemDocument.model_validate(
        without_edges(paper_document("gb"), graph=node_link(gb_digraph(), "links"))
    )
    reloaded = ProblemDocument.model_validate(json.loads(json.dumps(document.model_dump(mode="json"))))
    assert reloaded.to_problem().edges == document.to_problem().edges


def test_problem_to_document_writes_the_edge_list_form():
    problem = parse_problem(without_edges(paper_document("gb"), graph=node_link(gb_digraph(), "edges")))
    document = problem_to_document(problem)
    assert "graph" not in document and "adjacency" not in document
    assert [(edge["source"], edge["target"]) for edge in document["edges"]] == [
        (str(s), str(t)) for s, t in gb_digraph().edges
    ]
    assert parse_problem(document).edges == problem.edges


# --- adjacency matrix -----------------------------------------------------------------------------


def test_adjacency_of_the_papers_gb_gives_the_edge_list_problem():
    graph = gb_digraph()
    # networkx's adjacency matrix of a DiGraph has a_ij = 1 for an edge i → j: the paper's convention.
    matrix = nx.to_numpy_array(graph, nodelist=range(1, 6), dtype=int).tolist()
    assert matrix[1][3] == 1 and matrix[3][1] == 0  # 2 → 4: node 4 receives from node 2
    from_matrix = parse_problem(without_edges(paper_document("gb"), adjacency=matrix))
    row_by_row = sorted(GB_EDGES)
    assert from_matrix.edges == parse_problem(edge_list_document(row_by_row)).edges
    assert set(from_matrix.edges) == set(parse_problem(paper_document("gb")).edges)
    assert from_matrix.in_neighbours[3] == (1, 2)  # 𝒩_4 = {2, 3}


def test_adjacency_row_is_the_source_and_column_the_target():
    problem = parse_problem(small_document(adjacency=[[0, 1, 0], [0, 0, 0], [1, 0, 0]]))
    assert [(problem.node_ids[s], problem.node_ids[t]) for s, t in problem.edges] == [("a", "b"), ("c", "a")]


@pytest.mark.parametrize("graph", [{"adjacency": [[0]]}, {"graph": small_graph([], nodes=("a",))}, {}])
def test_a_single_node_needs_no_edges_in_any_form(graph):
    document = {"system": {"A": [[0.5]]}, "nodes": [{"id": "a", "C": [[1.0]]}], **graph}
    assert parse_problem(document).edges == ()


# --- errors ---------------------------------------------------------------------------------------


def test_adjacency_entry_other_than_0_or_1_is_named():
    matrix = nx.to_numpy_array(gb_digraph(), nodelist=range(1, 6), dtype=int).tolist()
    matrix[2][3] = 2
    errors = problem_errors(without_edges(paper_document("gb"), adjacency=matrix))
    assert errors == {"adjacency[2][3]": "adjacency[2][3] must be 0 or 1, got 2"}


def test_many_bad_adjacency_entries_are_summarised():
    nodes = {"system": {"A": [[1.1]]}, "nodes": [{"id": str(i), "C": [[1.0]]} for i in range(5)]}
    errors = problem_errors({**nodes, "adjacency": [[0 if i == j else 2 for j in range(5)] for i in range(5)]})
    assert len([field for field in errors if field.startswith("adjacency[")]) == 10
    assert errors["adjacency"] == "adjacency has 10 more entries not 0 or 1"


def test_adjacency_with_too_few_rows_gives_both_counts():
    matrix = nx.to_numpy_array(gb_digraph(), nodelist=range(1, 6), dtype=int).tolist()[:4]
    errors = problem_errors(without_edges(paper_document("gb"), adjacency=matrix))
    assert errors == {"adjacency": "adjacency has 4 rows but there are 5 nodes"}


def test_adjacency_row_of_the_wrong_length_is_named():
    errors = problem_errors(small_document(adjacency=[[0, 1, 0], [0, 0], [1, 0, 0]]))
    assert errors == {"adjacency[1]": "adjacency[1] has 2 entries but there are 3 nodes"}


def test_adjacency_diagonal_must_be_zero():
    errors = problem_errors(small_document(adjacency=[[0, 1, 0], [0, 1, 1], [1, 0, 0]]))
    assert errors["adjacency[1][1]"].startswith("adjacency[1][1] is 1, a self-loop on 'b'")


def test_adjacency_with_more_edges_than_the_limit():
    errors = problem_errors(small_document(adjacency=[[0, 1, 1], [1, 0, 1], [1, 1, 0]]), ProblemLimits(max_edges=5))
    assert errors == {"adjacency": "adjacency has 6 edges; at most 5 are allowed"}


def test_link_to_a_node_that_does_not_exist_is_named():
    links = [{"source": "a", "target": "b"}, {"source": "b", "target": "x"}]
    errors = problem_errors(small_document(graph=small_graph(links)))
    assert errors == {"graph.links[1].target": "graph.links[1].target 'x' is not a node"}


def test_errors_use_the_edge_list_key_the_graph_uses():
    graph = small_graph([])
    graph["edges"] = [{"source": "z", "target": "a"}]
    del graph["links"]
    assert problem_errors(small_document(graph=graph)) == {
        "graph.edges[0].source": "graph.edges[0].source 'z' is not a node"
    }


def test_self_loops_and_repeated_links_are_named():
    links = [{"source": "a", "target": "b"}, {"source": "c", "target": "c"}, {"source": "a", "target": "b"}]
    errors = problem_errors(small_document(graph=small_graph(links)))
    assert errors["graph.links[1]"].startswith("graph.links[1] is a self-loop on 'c'")
    assert errors["graph.links[2]"] == "graph.links[2] repeats graph.links[0] ('a' → 'b')"


def test_graph_nodes_must_be_the_documents_nodes():
    errors = problem_errors(small_document(graph=small_graph([], nodes=("a", "b", "q", "b"))))
    assert errors == {
        "graph.nodes[2].id": "graph.nodes[2].id 'q' is not a node",
        "graph.nodes[3].id": "graph.nodes[3].id 'b' repeats graph.nodes[1].id",
        "graph.nodes": "graph.nodes lacks node 'c' (nodes[2]); list every node once",
    }


def test_an_undirected_graph_is_refused_with_a_way_out():
    graph = {**small_graph([{"source": "a", "target": "b"}]), "directed": False}
    message = problem_errors(small_document(graph=graph))["graph.directed"]
    assert "DiGraph" in message and "to_directed()" in message


def test_graph_needs_exactly_one_edge_list():
    graph = {**small_graph([]), "edges": []}
    assert problem_errors(small_document(graph=graph)) == {
        "graph": "graph has both links and edges; give the edge list under one of them"
    }
    graph = small_graph([])
    del graph["links"]
    assert "graph has no edge list" in problem_errors(small_document(graph=graph))["graph.links"]


def test_graph_with_more_links_than_the_limit():
    links = [{"source": s, "target": t} for s, t in [("a", "b"), ("b", "c"), ("c", "a")]]
    errors = problem_errors(small_document(graph=small_graph(links)), ProblemLimits(max_edges=2))
    assert errors == {"graph.links": "graph.links has 3 entries; at most 2 are allowed"}


@pytest.mark.parametrize(
    ("forms", "field"),
    [
        ({"edges": [{"source": "a", "target": "b"}], "adjacency": [[0, 1, 0], [0, 0, 0], [0, 0, 0]]}, "adjacency"),
        ({"edges": [{"source": "a", "target": "b"}], "graph": small_graph([])}, "graph"),
        ({"graph": small_graph([]), "adjacency": [[0, 0, 0]] * 3}, "adjacency"),
    ],
)
def test_only_one_graph_form_may_be_given(forms, field):
    message = problem_errors(small_document(**forms))[field]
    assert message.startswith("give only one of edges, graph, adjacency")


def test_graph_errors_come_with_the_documents_other_errors():
    document = small_document(graph=small_graph([{"source": "a", "target": "x"}]))
    document["nodes"][0]["C"] = [[1.0, 2.0]]
    assert set(problem_errors(document)) == {"graph.links[0].target", "nodes[0].C"}


@pytest.mark.parametrize("node_id", [True, 1.5, None, [1, 2]])
def test_node_link_id_must_be_a_string_or_an_integer(node_id):
    errors = problem_errors(small_document(graph=small_graph([{"source": node_id, "target": "b"}])))
    assert errors == {"graph.links[0].source": "graph.links[0].source: Input should be a string or an integer"}


def test_the_schema_documents_each_graph_form():
    properties = ProblemDocument.model_json_schema()["properties"]
    assert "row = source, column = target" in properties["adjacency"]["description"]
    assert "node_link_data" in properties["graph"]["description"]
    assert "graph or adjacency" in properties["edges"]["description"]
