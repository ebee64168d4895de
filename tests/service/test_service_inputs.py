"""Inputs over HTTP: continuous-time plants, bad documents refused by field, and the comparison plot's
parameters, which are those of POST /designs/{id}/comparisons."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy.linalg import expm
from service_support import FAST, wait_status
from test_service_api import assert_problem

from service.app import create_app
from service.config import Settings
from service.schemas.comparisons import ComparisonRequest

A_C = [[0.0, 1.0], [2.0, -1.0]]
H = 0.1
NOISE = {"process": 0.2, "measurement": 0.1}


def document(**system: object) -> dict:
    return {
        "system": {
            "A": [list(row) for row in A_C],
            "B": [[0.0], [1.0]],
            "time": "continuous",
            "sample_period": H,
            **system,
        },
        "nodes": [{"id": "1", "C": [[1.0, 0.0]]}, {"id": "2", "C": [[0.0, 1.0]]}],
        "edges": [{"source": "1", "target": "2"}, {"source": "2", "target": "1"}],
        "options": {"noise": NOISE},
    }


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


@pytest.fixture(scope="module")
def designed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, int]]:
    """A continuous-time plant designed by a real worker, on an app of its own for the module's plots
    (as test_service_simulations.py's G_b: one design for many requests)."""
    path = tmp_path_factory.mktemp("inputs") / "dse.db"
    settings = Settings(database_url=f"sqlite:///{path}", workers=1, **FAST)
    with TestClient(create_app(settings)) as client:
        design_id = client.post("/designs", json=document()).json()["id"]
        assert wait_status(client, design_id, "succeeded", "failed")["outcome"] == "feasible"
        yield client, design_id


def refused(response) -> dict[str, str]:
    return {error["field"]: error["message"] for error in assert_problem(response, 422)["errors"]}


# --- continuous-time plants ----------------------------------------------------------------------


def test_a_continuous_plant_is_designed_sampled_and_kept_as_sent(designed) -> None:
    client, design_id = designed
    result = client.get(f"/designs/{design_id}/result").json()
    assert f"zero-order-hold sampling of the continuous-time plant, h = {H:g}" in result["message"]
    assert result["verification"]["passed"]
    assert client.get(f"/designs/{design_id}/problem").json()["system"] == document()["system"]
    archive = np.load(io.BytesIO(client.get(f"/designs/{design_id}/gains", params={"format": "npz"}).content))
    np.testing.assert_allclose(archive["A"], expm(np.array(A_C) * H), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(archive["A_continuous"], A_C)
    assert float(archive["sample_period"]) == H


@pytest.mark.parametrize(
    ("system", "field"),
    [
        ({"sample_period": None}, "system.sample_period"),
        ({"sample_period": 0}, "system.sample_period"),
        ({"time": "discrete"}, "system.sample_period"),
        ({"time": "sampled"}, "system.time"),
    ],
)
def test_time_errors_name_their_field(client: TestClient, system: dict, field: str) -> None:
    sent = document(**system)
    if "sample_period" in system and system["sample_period"] is None:
        del sent["system"]["sample_period"]
    assert list(refused(client.post("/designs", json=sent))) == [field]
    assert list(refused(client.post("/analyses", json=sent))) == [field]


# --- bad documents -------------------------------------------------------------------------------


def test_a_document_without_a_graph_is_refused(client: TestClient) -> None:
    sent = document()
    del sent["edges"]
    errors = refused(client.post("/designs", json=sent))
    assert list(errors) == ["edges"] and "adjacency" in errors["edges"]
    assert client.post("/analyses", json={**sent, "edges": []}).status_code == 200


def test_text_in_a_matrix_is_refused_by_path(client: TestClient) -> None:
    sent = document()
    sent["system"]["A"][0][1] = "1.5"
    errors = refused(client.post("/designs", json=sent))
    assert list(errors) == ["system.A[0][1]"] and "'1.5'" in errors["system.A[0][1]"]


def test_a_misspelt_field_gets_the_nearest_name(client: TestClient) -> None:
    sent = document()
    sent["edgs"] = sent.pop("edges")
    sent["options"]["max_iteration"] = 5
    errors = refused(client.post("/designs", json=sent))
    assert "did you mean 'edges'?" in errors["edgs"]
    assert "did you mean 'max_iterations'?" in errors["options.max_iteration"]


# --- the comparison plot takes the parameters of the comparison ----------------------------------


def test_the_plots_parameters_are_the_comparisons(client: TestClient) -> None:
    operation = client.get("/openapi.json").json()["paths"]["/designs/{design_id}/plots/comparison.{format}"]["get"]
    query = {parameter["name"] for parameter in operation["parameters"] if parameter["in"] == "query"}
    assert query - {"width", "height"} == set(ComparisonRequest.model_fields)


def test_the_plot_takes_noise_and_link_loss_as_json(designed) -> None:
    client, design_id = designed
    params = {
        "steps": 20,
        "runs": 3,
        "noise": json.dumps({"process": 0.5, "measurement": {"1": 0.2}}),
        "link_loss": json.dumps({"1->2": 0.1}),
        "estimators": ["design", "centralized_kalman"],
    }
    picture = client.get(f"/designs/{design_id}/plots/comparison.png", params=params)
    assert picture.status_code == 200, picture.text
    assert picture.content.startswith(b"\x89PNG")
    assert client.get(f"/designs/{design_id}/plots/comparison.svg", params={**params, "link_loss": "0.05"}).is_success


def test_the_plots_of_a_continuous_time_design_have_their_time_in_seconds(designed) -> None:
    client, design_id = designed
    label = f"<!-- time t = k·h [s] (h = {H:g} s) -->".encode()  # matplotlib's SVG keeps each text as a comment
    for path, params in (("errors.svg", {"steps": 20}), ("comparison.svg", {"steps": 20, "runs": 3})):
        picture = client.get(f"/designs/{design_id}/plots/{path}", params=params)
        assert picture.status_code == 200 and label in picture.content, path


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"noise": "{process: 1}"}, "query.noise"),
        ({"noise": json.dumps({"process": "0.1"})}, "query.noise.process.variance"),
        ({"noise": json.dumps({"proces": 0.1})}, "query.noise.proces"),
        ({"link_loss": "lots"}, "query.link_loss"),
        ({"link_loss": json.dumps({"1->9": 0.1})}, "link_loss['1->9']"),
        ({"runs": 0}, "runs"),
        ({"steps": "many"}, "query.steps"),
        ({"estimators": ["kalman"]}, "estimators[0]"),
        ({"consensus_gain": -1}, "consensus_gain"),
    ],
)
def test_each_bad_plot_parameter_is_named(designed, params: dict, field: str) -> None:
    client, design_id = designed
    errors = refused(client.get(f"/designs/{design_id}/plots/comparison.png", params={"steps": 5, **params}))
    assert field in errors, errors
    if field == "query.noise.proces":
        assert "did you mean 'process'?" in errors[field]


def test_the_stored_problem_is_the_normalised_document_the_reference_describes(client) -> None:
    """docs/reference/http.md: GET /designs/{id}/problem is the document as validated, not the bytes sent —
    defaults filled in, unused keys null, integers as floats, ids as strings — and it can be submitted again."""
    sent = {
        "system": {"A": [[1, 0], [0, 2]]},
        "nodes": [{"id": 1, "C": [[1, 0]]}, {"id": 2, "C": [[0, 1]]}],
        "edges": [{"source": 1, "target": 2}, {"source": 2, "target": 1}],
    }
    design_id = client.post("/designs", json=sent).json()["id"]
    stored = client.get(f"/designs/{design_id}/problem").json()
    assert stored != sent
    assert stored["system"]["A"] == [[1.0, 0.0], [0.0, 2.0]] and all(
        isinstance(x, float) for row in stored["system"]["A"] for x in row
    )
    assert [node["id"] for node in stored["nodes"]] == ["1", "2"] and stored["graph"] is None
    assert stored["options"]["max_iterations"] == 100 and stored["options"]["lyapunov"] == "auto"
    again = client.post("/designs", json=stored)
    assert again.status_code == 202, again.text
    assert client.get(f"/designs/{again.json()['id']}/problem").json() == stored
