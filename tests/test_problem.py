"""Validation of problem documents and arrays: every message names its field and the fault."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from dse_engine import (
    DesignOptions,
    Problem,
    ProblemDocument,
    ProblemError,
    ProblemLimits,
    design,
    load_problem,
    paper_document,
    parse_problem,
    problem_to_document,
    refusals,
)


def valid_document() -> dict[str, Any]:
    """A 2-state plant watched by three nodes on the ring 1 → 2 → 3 → 1."""
    return {
        "system": {"A": [[1.2, 0.0], [0.3, 0.5]], "B": [[1.0], [0.0]]},
        "nodes": [
            {"id": "1", "C": [[1.0, 0.0]]},
            {"id": "2", "C": [[0.0, 1.0]]},
            {"id": "3", "C": [[1.0, 1.0]]},
        ],
        "edges": [
            {"source": "1", "target": "2"},
            {"source": "2", "target": "3"},
            {"source": "3", "target": "1"},
        ],
    }


def problem_errors(data: dict[str, Any] | str, limits: ProblemLimits | None = None) -> dict[str, str]:
    """Parse ``data``, which must be invalid, and return {field: message} of every violation."""
    with pytest.raises(ProblemError) as raised:
        parse_problem(data, limits)
    return {error.field: error.message for error in raised.value.errors}


def test_valid_document_builds_the_problem_it_describes():
    problem = parse_problem(valid_document())
    assert (problem.n_states, problem.n_nodes, problem.n_inputs) == (2, 3, 1)
    assert problem.node_ids == ("1", "2", "3")
    assert problem.edges == ((0, 1), (1, 2), (2, 0))
    assert problem.in_neighbours == ((2,), (0,), (1,))
    assert_array_equal(problem.stacked_C(), [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])


def test_non_square_A_gives_its_shape():
    document = valid_document()
    document["system"] = {"A": [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]}
    assert problem_errors(document)["system.A"] == "system.A must be square, got 2×3"


@pytest.mark.parametrize("empty", [[], [[]]])
def test_empty_A_is_rejected(empty):
    document = valid_document()
    document["system"] = {"A": empty}
    assert problem_errors(document)["system.A"] == "system.A is empty; it must be n×n with n ≥ 1"


def test_B_with_the_wrong_number_of_rows_is_rejected():
    document = valid_document()
    document["system"]["B"] = [[1.0], [0.0], [2.0]]
    assert problem_errors(document)["system.B"] == "system.B has 3 rows, expected 2"


def test_B_given_as_empty_list_is_rejected_for_having_no_rows():
    """`"B": []` is a matrix with no rows, not one row per state: dse rejects it at system.B (omit B for no input)."""
    document = valid_document()
    document["system"]["B"] = []
    assert problem_errors(document) == {"system.B": "system.B has 0 rows, expected 2"}
    with pytest.raises(ProblemError) as raised:
        Problem.build([[0.5, 0.0], [0.0, 0.5]], [[[1.0, 0.0]]], B=[])
    assert [(e.field, e.message) for e in raised.value.errors] == [("system.B", "system.B has 0 rows, expected 2")]
    # a plant without input leaves B out: then it has one (empty) row per state
    assert Problem.build([[0.5, 0.0], [0.0, 0.5]], [[[1.0, 0.0]]]).B.shape == (2, 0)


def test_C_column_mismatch_names_the_node_and_the_plant_size():
    A = np.diag([1.0, 2.0, 3.0, 4.0, 5.0])
    C = [np.eye(1, 5, k) for k in range(3)] + [np.ones((1, 4))]
    with pytest.raises(ProblemError) as raised:
        Problem.build(A, C)
    assert [str(e) for e in raised.value.errors] == ["nodes[3].C has 4 columns but A is 5×5"]


def test_ragged_rows_are_reported_with_the_offending_row():
    document = valid_document()
    document["system"]["A"] = [[1.0, 0.0], [0.3]]
    document["nodes"][1]["C"] = [[0.0, 1.0], [1.0]]
    errors = problem_errors(document)
    assert errors["system.A"].startswith("system.A is ragged: row 1 has 1 entry but row 0 has 2")
    assert errors["nodes[1].C"].startswith("nodes[1].C is ragged: row 1 has 1 entry")


def test_ragged_row_message_spells_the_plural_of_entry():
    with pytest.raises(ProblemError) as raised:
        Problem.build([[1.0, 2.0, 3.0], [4.0, 5.0]], [[[1.0, 0.0, 0.0]]])
    assert str(raised.value) == "system.A is ragged: row 1 has 2 entries but row 0 has 3"


@pytest.mark.parametrize(
    ("original", "replacement", "field", "message"),
    [
        ('"A": [[1.2, 0.0]', '"A": [[1.2, NaN]', "system.A", "system.A[0][1] is nan"),
        ('"B": [[1.0], [0.0]]', '"B": [[1.0], [-Infinity]]', "system.B", "system.B[1][0] is -inf"),
        ('"C": [[1.0, 1.0]]', '"C": [[1.0, Infinity]]', "nodes[2].C", "nodes[2].C[0][1] is inf"),
    ],
)
def test_non_finite_entries_in_JSON_text_are_located(original, replacement, field, message):
    text = json.dumps(valid_document())
    assert original in text
    errors = problem_errors(text.replace(original, replacement, 1))
    assert errors == {field: f"{message}; entries must be finite"}


def test_non_finite_entries_in_numpy_arrays_are_located():
    A = np.array([[0.5, 0.0], [0.0, np.nan]])
    C = [np.array([[1.0, 0.0]]), np.array([[0.0, np.inf]])]
    with pytest.raises(ProblemError) as raised:
        Problem.build(A, C)
    assert [str(e) for e in raised.value.errors] == [
        "system.A[1][1] is nan; entries must be finite",
        "nodes[1].C[0][1] is inf; entries must be finite",
    ]


def test_one_dimensional_array_is_not_a_matrix():
    with pytest.raises(ProblemError, match=r"system\.A must be a matrix \(a list of rows\), got 1-D"):
        Problem.build(np.array([1.0, 2.0]), [np.eye(2)])


def test_duplicate_node_ids_point_at_the_first_use():
    document = valid_document()
    document["nodes"][2]["id"] = "1"
    errors = problem_errors(document)
    assert errors["nodes[2].id"] == "nodes[2].id '1' duplicates nodes[0].id"


def test_blank_node_id_is_rejected_by_build():
    with pytest.raises(ProblemError, match=r"nodes\[1\]\.id is empty"):
        Problem.build([[0.5]], [[[1.0]], [[1.0]]], node_ids=["a", "  "])


def test_unknown_edge_endpoints_name_the_edge_and_the_end():
    document = valid_document()
    document["edges"][2] = {"source": "3", "target": "9"}
    document["edges"][0] = {"source": "x", "target": "2"}
    errors = problem_errors(document)
    assert errors == {
        "edges[0].source": "edges[0].source 'x' is not a node",
        "edges[2].target": "edges[2].target '9' is not a node",
    }


def test_self_loop_is_rejected():
    document = valid_document()
    document["edges"].append({"source": "2", "target": "2"})
    assert problem_errors(document)["edges[3]"].startswith("edges[3] is a self-loop on '2'")


def test_duplicate_edge_names_the_edge_it_repeats():
    document = valid_document()
    document["edges"].append({"source": "2", "target": "3"})
    assert problem_errors(document)["edges[3]"] == "edges[3] repeats edges[1] ('2' → '3')"


def test_opposite_edges_are_not_duplicates():
    document = valid_document()
    document["edges"].append({"source": "2", "target": "1"})
    assert parse_problem(document).edges[-1] == (1, 0)


def test_empty_node_list_is_rejected():
    document = valid_document()
    document["nodes"], document["edges"] = [], []
    expected = {"nodes": "nodes is empty; at least one sensor node is required"}
    assert problem_errors(document) == expected


@pytest.mark.parametrize(
    ("limit", "field", "fragment"),
    [
        ({"max_states": 1}, "system.A", "system.A is 2×2; at most 1"),
        ({"max_nodes": 2}, "nodes", "nodes has 3 entries; at most 2 are allowed"),
        ({"max_stacked_states": 5}, "nodes", "N·n_x = 3·2 = 6 exceeds the limit of 5"),
        ({"max_inputs": 0}, "system.B", "at most 0 inputs are allowed"),
        ({"max_edges": 2}, "edges", "edges has 3 entries; at most 2 are allowed"),
    ],
)
def test_each_size_limit_is_enforced(limit, field, fragment):
    errors = problem_errors(valid_document(), replace(ProblemLimits(), **limit))
    assert list(errors) == [field]
    assert fragment in errors[field]


def test_outputs_per_node_limit_names_the_node():
    document = valid_document()
    document["nodes"][1]["C"] = [[0.0, 1.0], [1.0, 0.0]]
    errors = problem_errors(document, ProblemLimits(max_outputs_per_node=1))
    assert list(errors) == ["nodes[1].C"]
    assert errors["nodes[1].C"].startswith("nodes[1].C has 2 rows; at most 1 output")


def test_a_problem_at_every_limit_is_accepted():
    at_limit = ProblemLimits(
        max_states=2,
        max_nodes=3,
        max_stacked_states=6,
        max_inputs=1,
        max_outputs_per_node=1,
        max_edges=3,
    )
    assert parse_problem(valid_document(), at_limit).n_nodes == 3


def test_all_violations_are_reported_together():
    document = valid_document()
    document["system"]["B"] = [[1.0]]
    document["nodes"][0]["C"] = [[1.0, 0.0, 0.0]]
    document["edges"].append({"source": "1", "target": "7"})
    document["edges"].append({"source": "3", "target": "3"})
    with pytest.raises(ProblemError) as raised:
        parse_problem(document)
    fields = {error.field for error in raised.value.errors}
    assert fields == {"system.B", "nodes[0].C", "edges[3].target", "edges[4]"}
    for error in raised.value.errors:
        assert str(error) in str(raised.value)


def test_wrong_types_are_reported_with_their_path():
    document = valid_document()
    document["nodes"][0]["C"] = [[1.0, "one"]]
    document["system"]["A"] = "identity"
    document["edges"][1]["target"] = None
    errors = problem_errors(document)
    assert set(errors) == {"nodes[0].C[0][1]", "system.A", "edges[1].target"}
    assert errors["nodes[0].C[0][1]"].startswith("nodes[0].C[0][1]: Input should be a valid number")


def test_missing_required_field_is_named():
    document = valid_document()
    del document["nodes"][1]["C"]
    assert problem_errors(document) == {"nodes[1].C": "nodes[1].C: Field required"}


@pytest.mark.parametrize(
    ("where", "field"),
    [
        ((), "comment"),
        (("system",), "system.D"),
        (("nodes", 1), "nodes[1].R"),
        (("edges", 0), "edges[0].weight"),
        (("options",), "options.solver"),
    ],
)
def test_extra_keys_are_rejected(where, field):
    document = valid_document()
    document.setdefault("options", {})
    container = document
    for key in where:
        container = container[key]
    container[field.rsplit(".", 1)[-1]] = 1
    assert problem_errors(document)[field].endswith("Extra inputs are not permitted")


def test_out_of_range_option_is_named():
    document = valid_document()
    document["options"] = {"max_iterations": 0}
    assert "options.max_iterations" in problem_errors(document)


def test_relay_node_without_sensor_has_zero_outputs():
    document = valid_document()
    document["nodes"][1]["C"] = []
    problem = parse_problem(document)
    assert problem.C[1].shape == (0, 2)
    assert_array_equal(problem.stacked_C(), [[1.0, 0.0], [1.0, 1.0]])


def test_omitted_B_means_no_inputs():
    document = valid_document()
    del document["system"]["B"]
    assert parse_problem(document).B.shape == (2, 0)


def test_build_keeps_its_own_copy_of_the_arrays():
    A = np.array([[0.5, 0.0], [0.0, 0.5]])
    problem = Problem.build(A, [np.eye(2)])
    A[0, 0] = 99.0
    assert problem.A[0, 0] == 0.5


def test_node_ids_must_match_the_number_of_nodes():
    with pytest.raises(ProblemError):
        Problem.build([[0.5]], [[[1.0]], [[1.0]]], node_ids=["a"])


@pytest.mark.parametrize("relay", [False, True])
def test_problem_to_document_round_trips_through_parse_problem(relay):
    document = valid_document()
    document["options"] = {"max_iterations": 7, "tolerance": 1e-4}
    if relay:
        document["nodes"][2]["C"] = []
    original = parse_problem(document)
    copy = parse_problem(json.dumps(problem_to_document(original)))
    assert_array_equal(copy.A, original.A)
    assert_array_equal(copy.B, original.B)
    assert len(copy.C) == len(original.C)
    for mine, theirs in zip(copy.C, original.C, strict=True):
        assert mine.shape == theirs.shape
        assert_array_equal(mine, theirs)
    assert copy.node_ids == original.node_ids
    assert copy.edges == original.edges
    assert copy.options == original.options == DesignOptions(max_iterations=7, tolerance=1e-4)


def test_paper_documents_round_trip():
    for case in ("ga", "ga_c4prime", "gb"):
        original = paper_document(case)
        document = problem_to_document(parse_problem(original))
        assert document["system"] == original["system"]
        assert document["nodes"] == original["nodes"]
        assert document["edges"] == original["edges"]


def test_load_problem_reports_a_file_that_is_not_JSON(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{"system": ', encoding="utf-8")
    with pytest.raises(ProblemError) as raised:
        load_problem(path)
    (error,) = raised.value.errors
    assert error.field == "body"
    assert str(path) in error.message and "not valid JSON" in error.message


def test_load_problem_reads_a_valid_file(tmp_path):
    path = tmp_path / "problem.json"
    path.write_text(json.dumps(valid_document()), encoding="utf-8")
    assert load_problem(path).node_ids == ("1", "2", "3")


def test_full_mode_is_refused_by_design_only_and_the_default_takes_any_size():
    A = np.eye(5) * 0.5
    C = [np.eye(1, 5, k % 5) for k in range(9)]  # N·n_x = 45 > 40
    default = Problem.build(A, C)
    assert default.options.lyapunov == "auto" and refusals(default) == []
    full = Problem.build(A, C, options=DesignOptions(lyapunov="full"))  # analysis and simulation take it
    (error,) = refusals(full)
    assert error.field == "options.lyapunov"
    assert "N·n_x = 45 is above 40" in error.message and "block_diagonal" in error.message
    with pytest.raises(ProblemError) as raised:
        design(full)
    assert [e.field for e in raised.value.errors] == ["options.lyapunov"]


def test_with_options_checks_the_noise_as_build_does():
    problem = Problem.build(np.eye(2) * 0.5, [np.eye(2)])
    with pytest.raises(ProblemError) as raised:
        problem.with_options(DesignOptions(noise={"process": [[1, 2], [0, 1]], "measurement": {"9": 1}}))
    fields = sorted(e.field for e in raised.value.errors)
    assert fields == ["options.noise.measurement.9", "options.noise.process"]
    noisy = problem.with_options(DesignOptions(noise={"process": 0.5, "measurement": 0.1}))
    np.testing.assert_array_equal(noisy.noise.process, 0.5 * np.eye(2))
    np.testing.assert_array_equal(noisy.noise.measurement[0], 0.1 * np.eye(2))


def test_min_variance_without_noise_is_refused_by_design():
    problem = Problem.build(np.eye(2) * 0.5, [np.eye(2)], options=DesignOptions(objective="min_variance"))
    (error,) = refusals(problem)
    assert error.field == "options.noise"


def test_option_and_type_errors_do_not_hide_the_shape_errors_of_the_same_document():
    document = valid_document()
    document["options"] = {"max_iterations": 0}
    document["system"]["A"][0][1] = "x"
    document["nodes"][1]["C"] = [[1.0, 0.0, 0.0]]
    errors = problem_errors(document)
    assert set(errors) == {"options.max_iterations", "system.A[0][1]", "nodes[1].C"}
    assert errors["nodes[1].C"] == "nodes[1].C has 3 columns but A is 2×2"


def test_a_shape_error_already_named_by_pydantic_is_not_repeated():
    document = valid_document()
    document["options"] = {"tolerance": 0}
    document["system"]["A"] = [[1.0, 2.0], [3.0]]  # ragged: Problem.build names it, pydantic does not
    errors = problem_errors(document)
    assert set(errors) == {"options.tolerance", "system.A"}
    assert "ragged" in errors["system.A"]


@pytest.mark.parametrize("as_number", [True, False])
def test_node_ids_may_be_numbers_and_are_compared_as_text(as_number):
    document = valid_document()
    for k, node in enumerate(document["nodes"]):
        node["id"] = k + 1 if as_number else str(k + 1)
    document["edges"] = [{"source": 1, "target": "2"}, {"source": "2", "target": 3}, {"source": 3, "target": 1}]
    problem = parse_problem(document)
    assert problem.node_ids == ("1", "2", "3")
    assert problem.edges == ((0, 1), (1, 2), (2, 0))


@pytest.mark.parametrize("node_id", [True, 1.5, None, [1]])
def test_a_node_id_that_is_neither_text_nor_an_integer_is_named(node_id):
    document = valid_document()
    document["nodes"][0]["id"] = node_id
    document["edges"][0]["target"] = node_id
    errors = problem_errors(document)
    assert errors == {
        "nodes[0].id": "nodes[0].id: Input should be a string or an integer",
        "edges[0].target": "edges[0].target: Input should be a string or an integer",
    }


def test_the_schema_says_node_ids_may_be_numbers():
    schema = ProblemDocument.model_json_schema()["$defs"]
    node_id, source = schema["NodeSpec"]["properties"]["id"], schema["EdgeSpec"]["properties"]["source"]
    for where in (node_id, source):
        assert {option["type"] for option in where["anyOf"]} == {"string", "integer"}


def test_an_option_error_does_not_hide_the_edge_errors_either():
    document = valid_document()
    document["options"] = {"margin": 2}
    document["edges"].append({"source": 3, "target": "9"})
    document["edges"].append({"source": "2", "target": 3})  # repeats edges[1]
    errors = problem_errors(document)
    assert set(errors) == {"options.margin", "edges[3].target", "edges[4]"}
    assert errors["edges[3].target"] == "edges[3].target '9' is not a node"
