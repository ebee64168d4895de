"""One form of errors[].field everywhere, over the real app: a path into the body that was sent, whether a type
(pydantic) or a semantic (engine) check found the error. /designs' body is the problem document; /studies' holds
it under `problem`."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from test_service_api import assert_problem

from dse_engine import paper_document


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


def text_in_a():
    document = paper_document("gb")
    document["system"]["A"][0][1] = "x"
    return document, "system.A[0][1]"


def a_too_small():
    document = paper_document("gb")
    document["system"]["A"] = [[1.0, 0.0], [0.0, 2.0]]
    return document, "nodes[0].C"


def edge_to_nobody():
    document = paper_document("gb")
    document["edges"].append({"source": "1", "target": "9"})
    return document, "edges[6].target"


def fields(response) -> list[str]:
    return [error["field"] for error in assert_problem(response, 422)["errors"]]


@pytest.mark.parametrize("broken", [text_in_a, a_too_small, edge_to_nobody], ids=["type", "shape", "graph"])
def test_designs_and_studies_name_a_field_by_its_path_in_the_body(client: TestClient, broken) -> None:
    document, field = broken()
    assert field in fields(client.post("/designs", json=document))
    in_study = fields(client.post("/studies", json={"problem": document, "changes": ["remove_edge"]}))
    assert f"problem.{field}" in in_study
    assert all(name.startswith("problem.") for name in in_study)
