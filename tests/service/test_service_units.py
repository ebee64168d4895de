"""A plant's units do not decide its verdict, over the real app: the paper's G_b with a mode of 10⁹ that node 1
measures is jointly detectable, and a plant whose products overflow in floating point is refused naming the field,
before anything is queued."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from test_service_api import assert_problem

from dse_engine import paper_document


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


def gb_with(value: float) -> dict:
    document = paper_document("gb")
    document["system"]["A"][0][0] = value
    return document


@pytest.mark.parametrize("value", [1e9, 1e12, -1e100])
def test_a_huge_mode_that_node_1_measures_leaves_g_b_jointly_detectable(client: TestClient, value: float) -> None:
    response = client.post("/analyses", json=gb_with(value))
    assert response.status_code == 200, response.text
    analysis = response.json()
    assert analysis["jointly_detectable"] and analysis["undetectable_modes"] == []
    assert analysis["marginally_jointly_detectable"] and analysis["necessary_conditions_hold"]


@pytest.mark.parametrize("path", ["/analyses", "/designs"])
def test_a_plant_that_overflows_is_refused_naming_system_a(client: TestClient, path: str) -> None:
    errors = assert_problem(client.post(path, json=gb_with(1e308)), 422)["errors"]
    assert [error["field"] for error in errors] == ["system.A"]
    assert "overflow" in errors[0]["message"] and "system.A[0][0]" in errors[0]["message"]
    assert client.get("/designs").json()["items"] == []
