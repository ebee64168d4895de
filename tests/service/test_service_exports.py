"""GET /designs/{id}/gains?format=json|npz|mat against the real server: each file loads with the
tool its users have (scipy.io.loadmat, numpy.load) and holds the served gains and their error matrix."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import scipy.io
from service_problems import ENDLESS, quick
from service_support import Server, finished, wait_iterating, wait_status

from dse_engine import Gains, error_matrix, paper_document, parse_problem
from dse_engine.io.exports import gains_from_npz

PROBLEM_JSON = "application/problem+json"
GB = paper_document("gb")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory: Path = tmp_path_factory.mktemp("exports")
    server = Server(f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def client(server: Server) -> httpx.Client:
    return server.client


@pytest.fixture(scope="module")
def gb(client: httpx.Client) -> dict[str, Any]:
    """The paper's G_b, designed; with its gains as served in JSON, read by the engine."""
    design = finished(client, GB)
    assert design["outcome"] == "feasible", design
    served = client.get(f"/designs/{design['id']}/gains").json()
    problem = parse_problem(GB)
    return {"id": design["id"], "problem": problem, "json": served, "gains": Gains.from_document(served, problem)}


def assert_problem(response: httpx.Response, status: int) -> dict[str, Any]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    body = response.json()
    assert body["status"] == status and body["title"] and body["detail"]
    return body


def spectral_radius(S: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(S))))


def test_mat_loads_with_scipy_and_holds_the_served_gains_and_their_error_matrix(
    client: httpx.Client, gb: dict[str, Any]
) -> None:
    response = client.get(f"/designs/{gb['id']}/gains", params={"format": "mat"})
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/x-matlab-data"
    assert response.headers["content-disposition"] == f'attachment; filename="design-{gb["id"]}.mat"'

    mat = scipy.io.loadmat(io.BytesIO(response.content))
    problem, gains = gb["problem"], gb["gains"]
    ids = list(problem.node_ids)
    assert [str(np.squeeze(cell)) for cell in mat["node_ids"].ravel()] == ids
    np.testing.assert_array_equal(mat["W"], gains.W)
    for node_id, L in zip(ids, gains.L, strict=True):
        np.testing.assert_array_equal(mat[f"L_{node_id}"], L)
    for (s, t), M in zip(problem.edges, gains.M, strict=True):
        np.testing.assert_array_equal(mat[f"M_{ids[s]}_{ids[t]}"], M)

    S = mat["S"]
    np.testing.assert_allclose(S, error_matrix(problem, gains), rtol=0, atol=1e-12)
    rho = spectral_radius(S)
    assert rho < 1
    np.testing.assert_allclose(rho, gb["json"]["verification"]["spectral_radius"], rtol=1e-9)


def test_npz_loads_with_numpy_without_pickle_and_reads_back_as_the_same_gains(
    client: httpx.Client, gb: dict[str, Any]
) -> None:
    response = client.get(f"/designs/{gb['id']}/gains", params={"format": "npz"})
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/x-npz"
    assert response.headers["content-disposition"] == f'attachment; filename="design-{gb["id"]}.npz"'

    problem, gains = gb["problem"], gb["gains"]
    with np.load(io.BytesIO(response.content), allow_pickle=False) as archive:
        assert archive["node_ids"].tolist() == list(problem.node_ids)
        np.testing.assert_array_equal(archive["W"], gains.W)
        np.testing.assert_allclose(archive["S"], error_matrix(problem, gains), rtol=0, atol=1e-12)
        assert spectral_radius(archive["S"]) < 1
    read = gains_from_npz(response.content, problem)
    np.testing.assert_array_equal(read.W, gains.W)
    for ours, theirs in zip((*read.L, *read.M), (*gains.L, *gains.M), strict=True):
        np.testing.assert_array_equal(ours, theirs)


def test_json_is_the_default_format(client: httpx.Client, gb: dict[str, Any]) -> None:
    explicit = client.get(f"/designs/{gb['id']}/gains", params={"format": "json"})
    assert explicit.status_code == 200 and explicit.headers["content-type"] == "application/json"
    assert explicit.json() == gb["json"]


def test_an_unknown_format_is_a_422_naming_the_query_field(client: httpx.Client, gb: dict[str, Any]) -> None:
    body = assert_problem(client.get(f"/designs/{gb['id']}/gains", params={"format": "xlsx"}), 422)
    assert [error["field"] for error in body["errors"]] == ["query.format"]
    assert "'mat'" in body["errors"][0]["message"]


def test_unknown_design_is_404(client: httpx.Client) -> None:
    body = assert_problem(client.get("/designs/987654/gains", params={"format": "mat"}), 404)
    assert "987654" in body["detail"]


def test_a_design_without_gains_has_no_files(client: httpx.Client) -> None:
    blind = quick()
    for node in blind["nodes"]:
        node["C"] = [[0.0]]
    design = finished(client, blind)
    assert design["outcome"] == "not_detectable"
    for format in ("npz", "mat"):
        body = assert_problem(client.get(f"/designs/{design['id']}/gains", params={"format": format}), 409)
        assert "not_detectable" in body["detail"]


def test_a_design_not_finished_yet_is_409(client: httpx.Client) -> None:
    design = client.post("/designs", json=ENDLESS).json()
    try:
        wait_iterating(client, design["id"])
        for format in ("json", "npz", "mat"):
            body = assert_problem(client.get(f"/designs/{design['id']}/gains", params={"format": format}), 409)
            assert "running" in body["detail"]
    finally:
        client.post(f"/designs/{design['id']}/cancel")
    wait_status(client, design["id"], "cancelled")


def test_openapi_documents_the_file_media_types(client: httpx.Client) -> None:
    operation = client.get("/openapi.json").json()["paths"]["/designs/{design_id}/gains"]["get"]
    assert {"application/json", "application/x-npz", "application/x-matlab-data"} <= set(
        operation["responses"]["200"]["content"]
    )
    (format_parameter,) = [parameter for parameter in operation["parameters"] if parameter["name"] == "format"]
    assert format_parameter["in"] == "query"


def renamed(document: dict[str, Any], names: dict[str, str]) -> dict[str, Any]:
    """``document`` with node ids renamed (in the nodes and the edges)."""
    return {
        **document,
        "nodes": [{**node, "id": names.get(node["id"], node["id"])} for node in document["nodes"]],
        "edges": [{end: names.get(node_id, node_id) for end, node_id in edge.items()} for edge in document["edges"]],
    }


def test_ids_that_are_no_matlab_names_export_as_mat_and_npz(client: httpx.Client) -> None:
    """G_b with nodes 'a-b', 'a_b' (the same MATLAB name once sanitised) and 'ü': both files download, the .mat
    names its variables in node_variables / edge_variables, the .npz keeps the ids as they are."""
    document = renamed(GB, {"1": "a-b", "2": "a_b", "3": "ü"})
    design = finished(client, document)
    assert design["outcome"] == "feasible", design
    problem = parse_problem(document)
    gains = Gains.from_document(client.get(f"/designs/{design['id']}/gains").json(), problem)

    response = client.get(f"/designs/{design['id']}/gains", params={"format": "mat"})
    assert response.status_code == 200, response.text
    mat = scipy.io.loadmat(io.BytesIO(response.content))
    assert [str(np.squeeze(cell)) for cell in mat["node_ids"].ravel()] == ["a-b", "a_b", "ü", "4", "5"]
    nodes = [[str(np.squeeze(cell)) for cell in row] for row in mat["node_variables"]]
    assert nodes[:3] == [["L_a_b", "C_a_b"], ["L_a_b_2", "C_a_b_2"], ["L__", "C__"]]
    for (L_name, _), L in zip(nodes, gains.L, strict=True):
        np.testing.assert_array_equal(mat[L_name], L)
    edges = [str(np.squeeze(cell)) for cell in mat["edge_variables"].ravel()]
    for name, M in zip(edges, gains.M, strict=True):
        np.testing.assert_array_equal(mat[name], M)
    assert spectral_radius(mat["S"]) < 1

    response = client.get(f"/designs/{design['id']}/gains", params={"format": "npz"})
    assert response.status_code == 200, response.text
    with np.load(io.BytesIO(response.content), allow_pickle=False) as archive:
        np.testing.assert_array_equal(archive["L_a-b"], gains.L[0])
        np.testing.assert_array_equal(archive["L_ü"], gains.L[2])
        np.testing.assert_array_equal(archive["M_a-b_a_b"], gains.M[0])
    read = gains_from_npz(response.content, problem)
    for ours, theirs in zip((*read.L, *read.M), (*gains.L, *gains.M), strict=True):
        np.testing.assert_array_equal(ours, theirs)
