"""The paper's assumptions on hand-worked cases: PBH detectability, graph properties, findings.

Each case states the result derived on paper; the engine must reproduce it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import Problem, analyze, paper_problem
from dse_engine.checks.detectability import is_detectable, undetectable_modes
from dse_engine.model.graph import (
    is_minimal_strong_digraph,
    is_strongly_connected,
    redundant_edges,
    source_components,
)

NO_OUTPUT = np.zeros((0, 2))


def ring(n_nodes: int) -> list[tuple[int, int]]:
    return [(i, (i + 1) % n_nodes) for i in range(n_nodes)]


# --- PBH detectability -------------------------------------------------------------


def test_stable_plant_is_detectable_without_any_output():
    # Triangular A: eigenvalues 0.5 and −0.9, both inside the unit circle, so there is
    # nothing to observe and the PBH test has no eigenvalue to check.
    A = np.array([[0.5, 1.0], [0.0, -0.9]])
    assert undetectable_modes(A, NO_OUTPUT) == []
    assert is_detectable(A, NO_OUTPUT)


def test_unstable_unobserved_mode_is_not_detectable():
    # A = diag(2, 0.5): at λ = 2, [A − 2I; C] = [[0, 0], [0, −1.5], [0, 1]] has a zero first
    # column, rank 1 < 2. Measuring x_1 instead makes it rank 2; the stable x_2 may stay hidden.
    A = np.diag([2.0, 0.5])
    assert undetectable_modes(A, np.array([[0.0, 1.0]])) == [2.0]
    assert is_detectable(A, np.array([[1.0, 0.0]]))


def test_complex_unstable_pair_observed_and_unobserved():
    # R = [[1, −1], [1, 1]] has λ = 1 ± j (|λ| = √2) with eigenvectors (1, ∓j, 0) in
    # A = diag(R, 0.5). C = [1 0 0] gives C v = 1 ≠ 0 for both; C = [0 0 1] gives C v = 0.
    A = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.5]])
    assert is_detectable(A, np.array([[1.0, 0.0, 0.0]]))
    hidden = undetectable_modes(A, np.array([[0.0, 0.0, 1.0]]))
    assert_allclose(sorted(hidden, key=lambda z: z.imag), [1 - 1j, 1 + 1j], atol=1e-12)


def test_repeated_eigenvalue_needs_as_many_outputs_as_its_eigenvectors():
    # A = 2·I₂: λ = 2 has a 2-dimensional eigenspace. [A − 2I; C] = [0; C] has rank p,
    # so one output (C = [1 0]) leaves e_2 invisible and two (C = I) see everything.
    A = 2.0 * np.eye(2)
    assert undetectable_modes(A, np.array([[1.0, 0.0]])) == [2.0]
    assert is_detectable(A, np.eye(2))


@pytest.mark.parametrize(
    "A",
    [
        np.array([[1.0]]),
        np.array([[-1.0]]),
        np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]]),
    ],
    ids=["lambda=1", "lambda=-1", "rotation"],
)
def test_marginal_modes_on_the_unit_circle_must_be_observed(A):
    # |λ| = 1 is not asymptotically stable: an unobserved error there never decays.
    assert not is_detectable(A, np.zeros((0, A.shape[0])))
    assert is_detectable(A, np.eye(A.shape[0]))


def test_mode_just_inside_the_unit_circle_need_not_be_observed():
    assert is_detectable(np.array([[0.999]]), np.zeros((0, 1)))


def test_defective_unstable_eigenvalue_hidden_from_the_output():
    # A = [[3, 1], [−1, 1]]: trace 4, det 4, so λ = 2 twice; A − 2I = [[1, 1], [−1, −1]] has
    # rank 1 (a Jordan block) with eigenvector v = (1, −1). C = [1 1] gives C v = 0.
    A = np.array([[3.0, 1.0], [-1.0, 1.0]])
    assert not is_detectable(A, np.array([[1.0, 1.0]]))


def test_defective_eigenvalue_seen_through_its_eigenvector_is_detectable():
    # Same Jordan block, C = [1 0]: C v = 1 ≠ 0.
    A = np.array([[3.0, 1.0], [-1.0, 1.0]])
    assert is_detectable(A, np.array([[1.0, 0.0]]))


def test_not_jointly_detectable_finding_names_the_hidden_modes():
    # No node measures x_1 or x_2 of A = diag(R, 0.5) with R's λ = 1 ± j.
    A = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.5]])
    problem = Problem.build(A, [[[0.0, 0.0, 1.0]], [[0.0, 0.0, 2.0]]], [("1", "2"), ("2", "1")])
    analysis = analyze(problem)
    assert not analysis.jointly_detectable
    assert not analysis.marginally_jointly_detectable
    assert not analysis.necessary_conditions_hold
    assert_allclose(sorted(m.imag for m in analysis.undetectable_modes), [-1.0, 1.0], atol=1e-12)
    assert "λ = 1+1j" in analysis.findings[0] and "λ = 1-1j" in analysis.findings[0]
    assert analysis.findings[0].startswith("(C, A) is not detectable: no node measures the unstable modes λ = ")
    assert analysis.findings[0].endswith("add a sensor that sees them.")


# --- Assumption 1: marginal joint detectability on the paper's example ----------------


def test_paper_sensors_are_marginally_jointly_detectable():
    # A = diag(−1.5, 10, −2, −3, −2): every mode is unstable and C_k = e_kᵀ sees only x_k,
    # so removing node k hides x_k (for λ = −2 the eigenspace is span(e_3, e_5) and needs
    # both nodes 3 and 5). No node alone sees all five modes.
    analysis = analyze(paper_problem("ga"))
    assert analysis.jointly_detectable
    assert analysis.marginally_jointly_detectable
    assert all(analysis.node_essential.values())
    assert not any(analysis.node_detectable.values())
    assert "Assumption 1 (marginal joint detectability) holds" in " ".join(analysis.findings)


def test_strengthened_node_4_makes_node_2_redundant():
    # C4′ adds the row e_2ᵀ at node 4, so x_2 (λ = 10) is still seen without node 2;
    # every other node remains the only one to see its own mode.
    analysis = analyze(paper_problem("ga_c4prime"))
    assert analysis.jointly_detectable
    assert not analysis.marginally_jointly_detectable
    assert analysis.node_essential == {"1": True, "2": False, "3": True, "4": True, "5": True}
    (finding,) = [finding for finding in analysis.findings if finding.startswith("Assumption 1")]
    assert "does not hold because there is sensing to spare" in finding
    assert "stays detectable without node 2." in finding


# --- Assumption 3: strong connectivity and minimality --------------------------------


def test_paper_ring_is_a_minimal_strong_digraph():
    # Removing any edge of the 5-ring leaves its target unreachable.
    analysis = analyze(paper_problem("ga"))
    assert analysis.strongly_connected
    assert analysis.minimal_strong_digraph
    assert analysis.redundant_edges == ()
    assert "minimal strong digraph" in analysis.findings[-1]


def test_paper_ring_plus_chord_has_exactly_that_chord_redundant():
    # G_b = ring + 2→4. Without 2→4 the ring remains; without 3→4 node 3 has no way out;
    # without 2→3 node 3 is unreachable; the other ring edges are the only way into
    # nodes 5, 1, 2. So 2→4 is the one redundant edge.
    analysis = analyze(paper_problem("gb"))
    assert analysis.strongly_connected
    assert not analysis.minimal_strong_digraph
    assert analysis.redundant_edges == (("2", "4"),)
    assert "exceeded): edge 2→4 can be removed without losing strong connectivity." in analysis.findings[-1]


def test_single_node_without_edges_is_minimal():
    assert is_strongly_connected(1, [])
    assert is_minimal_strong_digraph(1, [])
    assert source_components(1, []) == [[0]]


def test_bidirectional_pair_is_minimal():
    # Dropping either direction leaves one node unable to reach the other.
    assert is_minimal_strong_digraph(2, [(0, 1), (1, 0)])


def test_complete_digraph_on_three_nodes_is_not_minimal():
    # Any one missing edge i→j is replaced by the path i→k→j.
    edges = [(i, j) for i in range(3) for j in range(3) if i != j]
    assert is_strongly_connected(3, edges)
    assert not is_minimal_strong_digraph(3, edges)
    assert redundant_edges(3, edges) == edges


def test_chain_is_not_strongly_connected():
    assert not is_strongly_connected(3, [(0, 1), (1, 2)])
    assert not is_minimal_strong_digraph(3, [(0, 1), (1, 2)])


def test_removing_a_ring_edge_breaks_strong_connectivity():
    for dropped in range(5):
        edges = [edge for k, edge in enumerate(ring(5)) if k != dropped]
        assert not is_strongly_connected(5, edges)


# --- Source components and the necessary condition -----------------------------------


def test_chain_has_its_head_as_only_source():
    assert source_components(3, [(0, 1), (1, 2)]) == [[0]]


def test_two_disjoint_cycles_are_both_sources():
    assert source_components(4, [(0, 1), (1, 0), (2, 3), (3, 2)]) == [[0, 1], [2, 3]]


def test_cycle_feeding_a_chain_is_the_only_source():
    assert source_components(4, [(0, 1), (1, 0), (1, 2), (2, 3)]) == [[0, 1]]


def test_the_graph_properties_agree_with_networkx_on_random_digraphs():
    """An independent computation of every property, on 60 random digraphs of 1 to 8 nodes."""
    import networkx as nx

    from dse_engine.model.graph import hop_distances

    rng = np.random.default_rng(7)
    for _ in range(60):
        n = int(rng.integers(1, 9))
        pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
        edges = [pairs[k] for k in np.flatnonzero(rng.random(len(pairs)) < rng.uniform(0.1, 0.6))]
        graph = nx.DiGraph(edges)
        graph.add_nodes_from(range(n))
        strong = nx.is_strongly_connected(graph)
        assert is_strongly_connected(n, edges) == strong
        expected = [e for e in edges if strong and nx.is_strongly_connected(nx.restricted_view(graph, [], [e]))]
        assert redundant_edges(n, edges) == expected
        condensed = nx.condensation(graph)
        sources = [sorted(condensed.nodes[c]["members"]) for c in condensed if condensed.in_degree(c) == 0]
        assert source_components(n, edges) == sorted(sources)
        reverse = graph.reverse()
        assert hop_distances(n, edges) == [dict(nx.single_source_shortest_path_length(reverse, i)) for i in range(n)]


def test_blind_source_component_defeats_a_jointly_detectable_network():
    # A = [[2]]: only node "sensor" measures x. With edge blind → sensor, node "blind" hears
    # from no one and cannot see λ = 2, so its error grows as 2^t whatever the gains, although
    # (C, A) as a whole is detectable.
    problem = Problem.build([[2.0]], [[[0.0]], [[1.0]]], [("blind", "sensor")], node_ids=["blind", "sensor"])
    analysis = analyze(problem)
    assert analysis.jointly_detectable
    assert not analysis.necessary_conditions_hold
    (component,) = analysis.source_components
    assert component.nodes == ("blind",)
    assert not component.jointly_detectable
    assert component.undetectable_modes == (2.0,)
    assert analysis.findings[0].startswith("Source component {blind}")
    assert "λ = 2" in analysis.findings[0]
    assert "Node sensor can estimate the state alone ((C_i, A) detectable)." in analysis.findings
    assert "the unstable mode λ = 2:" in analysis.findings[0] and "sees that mode" in analysis.findings[0]
    assert any("not strongly connected" in f and "{blind}" in f for f in analysis.findings)


def test_reversing_the_edge_makes_the_seeing_node_the_source():
    # Edge sensor → blind: the source {sensor} sees λ = 2 and feeds "blind".
    problem = Problem.build([[2.0]], [[[0.0]], [[1.0]]], [("sensor", "blind")], node_ids=["blind", "sensor"])
    analysis = analyze(problem)
    assert [c.nodes for c in analysis.source_components] == [("sensor",)]
    assert analysis.necessary_conditions_hold


def test_one_blind_cycle_among_two_sources_is_reported():
    # Cycles {1, 2} and {3, 4}; only node 2 measures x, so {3, 4} cannot see λ = 2.
    C = [[[0.0]], [[1.0]], [[0.0]], [[0.0]]]
    problem = Problem.build([[2.0]], C, [("1", "2"), ("2", "1"), ("3", "4"), ("4", "3")])
    analysis = analyze(problem)
    assert [(c.nodes, c.jointly_detectable) for c in analysis.source_components] == [
        (("1", "2"), True),
        (("3", "4"), False),
    ]
    assert not analysis.necessary_conditions_hold
    assert analysis.findings[0].startswith("Source component {3, 4}")


def test_analysis_dictionary_is_JSON_with_modes_split_into_parts():
    A = np.array([[1.0, -1.0], [1.0, 1.0]])
    problem = Problem.build(A, [[[0.0, 0.0]]])
    data = json.loads(json.dumps(analyze(problem).to_dict()))
    modes = sorted(data["undetectable_modes"], key=lambda m: m["imag"])
    parts = [[m["real"], m["imag"], m["abs"]] for m in modes]
    assert_allclose(parts, [[1, -1, 2**0.5], [1, 1, 2**0.5]], atol=1e-12)
    assert data["nodes"] == {"1": {"detectable": False, "essential": False}}
    assert data["necessary_conditions_hold"] is False


def test_findings_name_one_thing_in_the_singular_and_several_in_the_plural():
    # Every node sees x (λ = 2) alone. The ring 1→2→3→1 with 1→3 and 2→1 added: without 2→3
    # (1→3 remains), without 1→3 or without 2→1 (the ring remains) it stays strongly connected.
    edges = [("1", "2"), ("2", "3"), ("3", "1"), ("1", "3"), ("2", "1")]
    problem = Problem.build([[2.0]], [[[1.0]], [[1.0]], [[1.0]]], edges)
    findings = analyze(problem).findings
    assert "stays detectable without any one of nodes 1, 2 and 3." in findings[0]
    assert findings[1] == "Nodes 1, 2 and 3 can estimate the state alone ((C_i, A) detectable)."
    assert "exceeded): edges 2→3, 1→3 and 2→1 can each be removed (one at a time) without" in findings[-1]
    single = analyze(Problem.build([[2.0]], [[[1.0]], [[0.0]]], [("1", "2"), ("2", "1")])).findings
    assert "stays detectable without node 2." in single[0]
    assert single[1] == "Node 1 can estimate the state alone ((C_i, A) detectable)."
    downstream = analyze(Problem.build([[0.5]], [[[1.0]], [[1.0]], [[1.0]]], [("1", "3"), ("2", "3")])).findings
    assert downstream[-1].endswith("downstream of the source components {1} and {2}.")
