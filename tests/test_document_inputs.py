"""Bad input that used to get through the problem document: no graph, numbers as text, misspelt fields."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dse_engine import ProblemDocument, ProblemError, parse_problem
from dse_engine.model.document_checks import known_fields


def two_nodes(**graph: object) -> dict:
    return {
        "system": {"A": [[0.5, 1], [0, 0.8]]},
        "nodes": [{"id": "1", "C": [[1, 0]]}, {"id": "2", "C": [[0, 1]]}],
        **graph,
    }


def errors_of(document: dict | str) -> dict[str, str]:
    with pytest.raises(ProblemError) as raised:
        parse_problem(document)
    return {error.field: error.message for error in raised.value.errors}


# --- (a) a graph is required ---------------------------------------------------------------------


@pytest.mark.parametrize("graph", [{}, {"graph": None, "adjacency": None}])
def test_two_nodes_without_a_graph_are_refused_naming_the_graph_fields(graph: dict) -> None:
    errors = errors_of(two_nodes(**graph))
    assert list(errors) == ["edges"]
    assert all(form in errors["edges"] for form in ("edges", "graph", "adjacency"))
    assert '"edges": []' in errors["edges"]


def test_an_explicit_empty_edge_list_is_nodes_that_do_not_communicate() -> None:
    assert parse_problem(two_nodes(edges=[])).edges == ()


def test_a_single_node_needs_no_graph() -> None:
    document = {"system": {"A": [[0.5]]}, "nodes": [{"id": "1", "C": [[1]]}]}
    assert parse_problem(document).edges == ()


def test_a_missing_graph_is_reported_with_type_errors() -> None:
    document = two_nodes()
    document["nodes"][0]["C"] = [[1, "0"]]
    assert set(errors_of(document)) == {"nodes[0].C[0][1]", "edges"}


def test_a_stored_dump_validates_again() -> None:
    """A validated document dumps ``edges`` always, so a stored one is read back whatever graph form it had."""
    document = ProblemDocument.model_validate(two_nodes(adjacency=[[0, 1], [1, 0]]))
    again = ProblemDocument.model_validate(document.model_dump(mode="json"))
    assert again.to_problem().edges == ((0, 1), (1, 0))


# --- (b) a matrix entry is a number --------------------------------------------------------------


@pytest.mark.parametrize(
    ("where", "value", "field"),
    [
        (("system", "A", 0, 1), "1.5", "system.A[0][1]"),
        (("system", "A", 1, 0), True, "system.A[1][0]"),
        (("nodes", 1, "C", 0, 1), "1", "nodes[1].C[0][1]"),
        (("adjacency", 0, 1), "1", "adjacency[0][1]"),
    ],
)
def test_text_and_booleans_in_a_matrix_are_refused_by_path(where: tuple, value: object, field: str) -> None:
    document = two_nodes(adjacency=[[0, 1], [1, 0]])
    container = document
    for key in where[:-1]:
        container = container[key]
    container[where[-1]] = value
    for form in (document, json.dumps(document)):
        errors = errors_of(form)
        assert list(errors) == [field]
        assert errors[field].startswith(f"{field}: Input should be a valid number")
        assert (repr(value) if isinstance(value, str) else "true") in errors[field]


def test_text_in_b_and_in_a_covariance_is_refused() -> None:
    document = two_nodes(edges=[])
    document["system"]["B"] = [["1"], [0]]
    document["options"] = {"noise": {"process": "0.1", "measurement": {"1": [["0.2"]]}}}
    errors = errors_of(document)
    assert "system.B[0][0]" in errors
    assert "options.noise.process.variance" in errors
    assert any(field.startswith("options.noise.measurement") for field in errors)


@pytest.mark.parametrize("value", [0, 1, "true", "yes"])
def test_a_flag_is_true_or_false_as_json_writes_them(value: object) -> None:
    document = two_nodes(edges=[])
    document["options"] = {"loss_margin": value}
    assert list(errors_of(document)) == ["options.loss_margin"]
    document["options"] = {"loss_margin": True}
    assert parse_problem(document).options.loss_margin is True


def test_integers_and_floats_stay_numbers() -> None:
    document = two_nodes(edges=[])
    document["system"]["A"] = [[1, 2], [3, 4.5]]
    document["options"] = {"noise": {"process": 1, "measurement": [[2]]}}
    problem = parse_problem(document)
    np.testing.assert_array_equal(problem.A, [[1.0, 2.0], [3.0, 4.5]])
    assert problem.A.dtype == np.float64
    np.testing.assert_array_equal(problem.noise.process, np.eye(2))
    np.testing.assert_array_equal(parse_problem(json.dumps(document)).A, problem.A)


# --- (c) a misspelt field gets the nearest name ----------------------------------------------------


@pytest.mark.parametrize(
    ("misspelt", "field", "nearest"),
    [
        ((), "edgs", "edges"),
        ((), "adjacancy", "adjacency"),
        (("system",), "system.sample_perod", "sample_period"),
        (("nodes", 0), "nodes[0].ID", "id"),
        (("options",), "options.max_iteration", "max_iterations"),
        (("options", "noise"), "options.noise.proces", "process"),
        (("edges", 0), "edges[0].sourc", "source"),
    ],
)
def test_a_misspelt_field_gets_did_you_mean(misspelt: tuple, field: str, nearest: str) -> None:
    document = two_nodes(edges=[{"source": "1", "target": "2"}])
    document["options"] = {"noise": {"process": 0.1}}
    container = document
    for key in misspelt:
        container = container[key]
    container[field.rsplit(".", 1)[-1]] = 1
    errors = errors_of(document)
    assert f"did you mean '{nearest}'?" in errors[field]
    assert errors[field].endswith("Extra inputs are not permitted")


def test_a_field_like_no_other_gets_no_guess() -> None:
    errors = errors_of({**two_nodes(edges=[]), "comment": "x"})
    assert errors == {"comment": "comment: Extra inputs are not permitted"}


def test_known_fields_follow_the_document_into_lists_and_options() -> None:
    assert known_fields(ProblemDocument, ()) == ["adjacency", "edges", "graph", "nodes", "options", "system"]
    assert known_fields(ProblemDocument, ("nodes", 3)) == ["C", "id"]
    assert "process" in known_fields(ProblemDocument, ("options", "noise"))
    assert known_fields(ProblemDocument, ("options", "noise", "measurement")) == []
