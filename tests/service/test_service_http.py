"""HTTP itself, over the real app (real worker processes, a real SQLite file): Allow on every
405, HEAD, request bodies that are not JSON, all errors of a document at once, and /docs
working without internet (its assets come from the app)."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient
from service_problems import quick

from service.errors import PROBLEM_JSON

MAX_BODY = 50_000


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client(max_body_bytes=MAX_BODY)


def problem(response, status: int) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    return response.json()


def allowed(response) -> set[str]:
    return {method.strip() for method in response.headers["allow"].split(",")}


@pytest.mark.parametrize(
    ("method", "path", "methods"),
    [
        ("DELETE", "/designs/1", {"GET", "HEAD"}),
        ("PUT", "/designs", {"GET", "HEAD", "POST"}),
        ("GET", "/analyses", {"POST"}),
        ("HEAD", "/analyses", {"POST"}),
        ("DELETE", "/designs/1/cancel", {"POST"}),
        ("PATCH", "/designs/1/plots/errors.png", {"GET", "HEAD"}),
        ("POST", "/health", {"GET", "HEAD"}),
    ],
)
def test_every_405_names_the_methods_the_path_supports(client: TestClient, method, path, methods) -> None:
    response = client.request(method, path)
    assert response.status_code == 405
    assert allowed(response) == methods
    if method != "HEAD":
        assert method in problem(response, 405)["detail"]


def test_head_is_answered_like_get_without_a_body(client: TestClient) -> None:
    design_id = client.post("/designs", json=quick()).json()["id"]
    for path in ("/health", "/designs", f"/designs/{design_id}", "/openapi.json", "/designs/424242"):
        get, head = client.get(path), client.head(path)
        assert head.status_code == get.status_code, path
        assert head.headers["content-type"] == get.headers["content-type"]
        assert head.headers["content-length"] == str(len(get.content))
        assert head.content == b""


def test_a_body_without_content_type_or_with_another_is_415_naming_what_to_send(client: TestClient) -> None:
    for headers, fragment in [({}, "no Content-Type header"), ({"content-type": "text/plain"}, "'text/plain'")]:
        for path in ("/designs", "/analyses"):
            errors = problem(client.post(path, content=b'{"system": {}}', headers=headers), 415)["errors"]
            assert [error["field"] for error in errors] == ["header.content-type"]
            assert fragment in errors[0]["message"]
            assert "Content-Type: application/json" in errors[0]["message"]
    errors = problem(client.post("/designs"), 422)["errors"]
    assert errors == [{"field": "body", "message": errors[0]["message"]}]
    assert "no body" in errors[0]["message"]


def test_malformed_json_is_located_by_line_and_column(client: TestClient) -> None:
    text = b'{\n  "system": {"A": [[1.0]]},\n  "nodes" []\n}'
    response = client.post("/analyses", content=text, headers={"content-type": "application/json"})
    errors = problem(response, 422)["errors"]
    message = "the body is not valid JSON: line 3, column 11: Expecting ':' delimiter"
    assert errors == [{"field": "body", "message": message}]


@pytest.mark.parametrize("path", ["/analyses", "/designs"])
def test_option_type_and_shape_errors_of_one_body_come_together(client: TestClient, path) -> None:
    document = quick()
    document["system"]["A"] = [[1.2, "x"], [0.0, 0.5]]
    document["nodes"][0]["C"] = [[1.0, 0.0]]
    document["nodes"][1]["C"] = [[1.0, 0.0, 0.0]]
    document["options"] = {"max_iterations": 0}
    body = problem(client.post(path, json=document), 422)
    fields = {error["field"]: error["message"] for error in body["errors"]}
    assert set(fields) == {"options.max_iterations", "system.A[0][1]", "nodes[1].C"}
    assert fields["nodes[1].C"] == "nodes[1].C has 3 columns but A is 2×2"
    assert all(field in body["detail"] for field in fields)


def test_numeric_node_ids_are_accepted_over_http(client: TestClient) -> None:
    document = quick()
    document["nodes"] = [{"id": 1, "C": [[1.0]]}, {"id": 2, "C": [[0.5]]}]
    document["edges"] = [{"source": 1, "target": 2}, {"source": "2", "target": 1}]
    response = client.post("/analyses", json=document)
    assert response.status_code == 200, response.text
    assert set(response.json()["nodes"]) == {"1", "2"}


def test_docs_load_only_assets_that_the_app_serves(client: TestClient) -> None:
    expected = {".js": "text/javascript", ".css": "text/css", ".png": "image/png"}
    for page in ("/docs", "/redoc"):
        html = client.get(page)
        assert html.status_code == 200 and html.headers["content-type"].startswith("text/html")
        urls = re.findall(r'(?:href|src)="([^"]+)"', html.text)
        assert urls, f"{page} references no assets"
        assert not [url for url in urls if not url.startswith("/")], f"{page} loads from outside: {urls}"
        assert not re.search(r"(https?:)?//\w", html.text), f"{page} names another host"
        for url in urls:
            asset = client.get(url)
            assert asset.status_code == 200, url
            assert asset.headers["content-type"].startswith(expected[url[url.rindex(".") :]]), url
            assert len(asset.content) > 1000
    assert '"validatorUrl": null' in client.get("/docs").text  # no badge fetched from validator.swagger.io
    assert client.get("/docs/oauth2-redirect").status_code == 200
    problem(client.get("/docs/assets/no-such-file.js"), 404)


def test_openapi_lists_413_where_a_body_is_read_and_429_where_designs_are_queued(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    with_body = [(path, method) for path, ops in paths.items() for method, op in ops.items() if "requestBody" in op]
    assert {("/designs", "post"), ("/analyses", "post"), ("/designs/{design_id}/simulations", "post")} <= set(with_body)
    for path, method in with_body:
        assert "413" in paths[path][method]["responses"], path
        too_big = client.request(method, path.replace("{design_id}", "1"), content=b" " * (MAX_BODY + 1))
        problem(too_big, 413)
    assert "429" in paths["/designs"]["post"]["responses"]
    without_body = [(p, m) for p, ops in paths.items() for m, op in ops.items() if "requestBody" not in op]
    assert without_body and all("413" not in paths[p][m]["responses"] for p, m in without_body)
