"""Validation messages in this API's terms, over the real app: a NaN is not a finite number, an id too long is
counted in characters, a null body is not an object, a body that is not JSON is a 415, an unknown key gets the
closest allowed one."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from test_service_api import assert_problem

from dse_engine import paper_document


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


def errors(response, status: int = 422) -> dict[str, str]:
    return {error["field"]: error["message"] for error in assert_problem(response, status)["errors"]}


def test_a_nan_tolerance_must_be_a_finite_number(client: TestClient) -> None:
    for sent in ("NaN", "Infinity"):
        found = errors(client.post("/designs", json={**paper_document("gb"), "options": {"tolerance": sent}}))
        assert found == {"options.tolerance": f"options.tolerance: must be a finite number, not '{sent}'"}


def test_an_id_too_long_is_counted_in_characters(client: TestClient) -> None:
    document = paper_document("gb")
    document["nodes"][0]["id"] = "x" * 100
    assert errors(client.post("/designs", json=document))["nodes[0].id"].endswith("at most 64 characters, not 100")


def test_a_null_body_must_be_an_object(client: TestClient) -> None:
    for path in ("/designs", "/analyses"):
        found = errors(client.post(path, content=b"null", headers={"content-type": "application/json"}))
        assert found == {"body": "the body is JSON null; it must be a JSON object"}


def test_a_body_that_is_not_json_is_an_unsupported_media_type(client: TestClient) -> None:
    sent = json.dumps(paper_document("gb"))
    response = client.post("/designs", content=sent, headers={"content-type": "text/plain"})
    assert assert_problem(response, 415)["title"] == "Unsupported Media Type"
    assert client.get("/designs").json()["items"] == []


def test_an_unknown_key_gets_the_closest_allowed_one(client: TestClient) -> None:
    design = client.post("/designs", json=paper_document("gb")).json()["id"]
    simulation = errors(client.post(f"/designs/{design}/simulations", json={"stepz": 10}))
    assert simulation["stepz"] == "stepz: is not a known key; did you mean 'steps'?"
    options = errors(client.post("/designs", json={**paper_document("gb"), "options": {"tolerence": 1e-3}}))
    assert options == {"options.tolerence": "options.tolerence: is not a known key; did you mean 'tolerance'?"}
    nothing_close = errors(client.post("/designs", json={**paper_document("gb"), "zzz": 1}))["zzz"]
    assert "'system'" in nothing_close and "did you mean" not in nothing_close
