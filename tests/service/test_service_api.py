"""The API in-process (TestClient) on a real SQLite file with real worker processes."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from service_problems import ENDLESS, quick, stubborn
from service_support import wait_for, wait_status

from service.db.database import Database
from service.store.problems import stored_problem
from service.store.repository import DesignStore

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL

PROBLEM_JSON = "application/problem+json"


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client()


def assert_problem(response, status: int) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    body = response.json()
    assert body["status"] == status
    assert body["title"] and body["detail"]
    return body


def test_a_design_is_accepted_solved_and_simulated(client: TestClient, database: Database) -> None:
    response = client.post("/designs", json=quick())
    assert response.status_code == 202
    design = response.json()
    assert design["status"] == "queued"
    assert response.headers["location"] == f"/designs/{design['id']}"

    done = wait_status(client, design["id"], "succeeded", "failed")
    assert done["status"] == "succeeded" and done["outcome"] == "feasible"
    assert done["attempt"] == 1 and done["finished_at"] >= done["started_at"] >= done["created_at"]
    assert done["progress"]["index"] == done["iterations"]
    assert done["verification"]["passed"] and done["verification"]["spectral_radius"] < 1

    history = client.get(f"/designs/{design['id']}/history").json()
    assert [row["index"] for row in history["iterations"]] == list(range(done["iterations"] + 1))

    gains = client.get(f"/designs/{design['id']}/gains").json()
    assert gains["node_ids"] == ["1", "2"]
    np.testing.assert_allclose(np.sum(gains["W"], axis=1), 1.0, atol=1e-9)
    assert gains["verification"]["passed"]
    # JSON carries float64 exactly (shortest round-trip repr): the served gains are the stored bits.
    row = DesignStore(database).get(design["id"])
    stored = DesignStore(database).gains(row, stored_problem(row))
    assert np.array(gains["W"]).tobytes() == stored.W.tobytes()

    simulation = client.post(f"/designs/{design['id']}/simulations", json={"steps": 30, "seed": 3})
    assert simulation.status_code == 200
    norms = simulation.json()["error_norms"]
    assert set(norms) == {"1", "2"} and all(len(values) == 31 for values in norms.values())
    assert max(values[-1] for values in norms.values()) < 1e-9 * max(values[0] for values in norms.values())


def test_simulation_takes_initial_states_and_checks_them(client: TestClient) -> None:
    design_id = client.post("/designs", json=quick()).json()["id"]
    wait_status(client, design_id, "succeeded")
    url = f"/designs/{design_id}/simulations"

    given = client.post(url, json={"steps": 2, "x0": [1.0], "xhat0": [0.0], "trajectories": True}).json()
    assert given["error_norms"]["1"][0] == pytest.approx(1.0)
    assert given["trajectories"]["x"][0] == [1.0]

    body = assert_problem(client.post(url, json={"steps": 2, "x0": [1.0, 2.0]}), 422)
    assert body["errors"][0]["field"] == "x0"
    assert_problem(client.post(url, json={"steps": 10**9}), 422)
    assert_problem(client.post(url, json={"steps": -1}), 422)
    assert_problem(client.post(url, json={"steps": 2, "colour": "red"}), 422)


def test_idempotent_resubmission(client: TestClient) -> None:
    headers = {"Idempotency-Key": "pipeline-run-17"}
    first = client.post("/designs", json=quick(), headers=headers)
    # The same document spelled differently (defaults written out) is the same body.
    respelled = {**quick(), "options": {"max_iterations": 100}}
    again = client.post("/designs", json=respelled, headers=headers)
    assert first.status_code == again.status_code == 202
    assert again.json()["id"] == first.json()["id"]
    assert again.headers["location"] == first.headers["location"]
    assert again.headers["idempotent-replayed"] == "true"

    body = assert_problem(client.post("/designs", json=quick(a=1.5), headers=headers), 422)
    assert "pipeline-run-17" in body["detail"] and str(first.json()["id"]) in body["detail"]

    other = client.post("/designs", json=quick(), headers={"Idempotency-Key": "pipeline-run-18"})
    assert other.json()["id"] != first.json()["id"]
    assert client.get("/designs").json()["total"] == 2


def test_bad_bodies_are_problem_json_with_fields(client: TestClient) -> None:
    shapes = {
        "system": {"A": [[1.0, 0.0], [0.0, 1.0]]},
        "nodes": [{"id": "1", "C": [[1.0, 0.0, 0.0]]}],
        "edges": [{"source": "1", "target": "9"}],
    }
    body = assert_problem(client.post("/designs", json=shapes), 422)
    fields = {error["field"]: error["message"] for error in body["errors"]}
    assert "3 columns" in fields["nodes[0].C"] and "2×2" in fields["nodes[0].C"]
    assert "edges[0].target" in fields

    types = {"system": {"A": "not a matrix"}, "nodes": [{"C": [[1.0]]}], "colour": 1}
    body = assert_problem(client.post("/designs", json=types), 422)
    assert {"system.A", "nodes[0].id", "colour"} <= {error["field"] for error in body["errors"]}

    garbled = client.post("/designs", content=b"{not json", headers={"content-type": "application/json"})
    assert assert_problem(garbled, 422)["errors"][0]["field"] == "body"
    assert_problem(client.post("/designs"), 422)
    assert_problem(client.post("/analyses", json=shapes), 422)
    assert_problem(client.get("/designs", params={"status": "sleeping"}), 422)
    assert_problem(client.get("/designs", params={"limit": 0}), 422)
    assert assert_problem(client.get("/designs/abc"), 422)["errors"][0]["field"] == "path.design_id"


def test_limits_come_from_the_settings(make_client) -> None:
    client = make_client(max_states=1)
    body = assert_problem(client.post("/designs", json=stubborn(3)), 422)
    assert body["errors"][0]["field"] == "system.A"
    assert client.post("/designs", json=quick()).status_code == 202


def test_unknown_ids_and_paths_are_problem_json(client: TestClient) -> None:
    for path in ("/designs/424242", "/designs/424242/gains", "/designs/424242/history"):
        assert "424242" in assert_problem(client.get(path), 404)["detail"]
    assert_problem(client.post("/designs/424242/cancel"), 404)
    assert_problem(client.post("/designs/424242/simulations", json={"steps": 3}), 404)
    assert_problem(client.get("/no/such/thing"), 404)
    assert_problem(client.delete("/designs"), 405)


def test_gains_wait_for_a_feasible_design(make_client) -> None:
    client = make_client()
    not_found = client.post("/designs", json=stubborn(2)).json()["id"]
    queued = client.post("/designs", json=quick()).json()["id"]
    assert "queued" in assert_problem(client.get(f"/designs/{queued}/gains"), 409)["detail"]

    done = wait_status(client, not_found, "succeeded")
    assert done["outcome"] == "not_found" and done["iterations"] == 2
    assert "not_found" in assert_problem(client.get(f"/designs/{not_found}/gains"), 409)["detail"]
    assert_problem(client.post(f"/designs/{not_found}/simulations", json={"steps": 3}), 409)


def test_list_is_newest_first_filtered_and_paginated(client: TestClient) -> None:
    ids = [client.post("/designs", json=quick(a=1.0 + k / 10)).json()["id"] for k in range(3)]
    for design_id in ids:
        wait_status(client, design_id, "succeeded")
    cancelled = client.post("/designs", json=ENDLESS).json()["id"]
    client.post(f"/designs/{cancelled}/cancel")
    wait_status(client, cancelled, "cancelled")

    page = client.get("/designs", params={"limit": 2}).json()
    assert [item["id"] for item in page["items"]] == [cancelled, ids[2]]
    assert page["total"] == 4
    rest = client.get("/designs", params={"limit": 2, "offset": 2}).json()
    assert [item["id"] for item in rest["items"]] == [ids[1], ids[0]]
    succeeded = client.get("/designs", params={"status": "succeeded"}).json()
    assert {item["id"] for item in succeeded["items"]} == set(ids)


def test_analysis_is_synchronous(client: TestClient) -> None:
    analysis = client.post("/analyses", json=quick()).json()
    assert analysis["jointly_detectable"] and analysis["strongly_connected"]
    assert set(analysis["nodes"]) == {"1", "2"}


def test_health_ready_and_openapi(client: TestClient) -> None:
    assert client.get("/health").json() == {"status": "ok"}
    # a worker counts once it has warmed up (one tiny design), which takes seconds after the start
    wait_for(lambda: client.get("/ready").status_code == 200, "/ready")
    ready = client.get("/ready").json()
    assert ready["status"] == "ready" and ready["workers_alive"] == ready["workers"] == 1
    spec = client.get("/openapi.json").json()
    submit = spec["paths"]["/designs"]["post"]
    assert submit["requestBody"]["content"]["application/json"]["schema"]["$ref"].endswith("ProblemDocument")
    assert "application/problem+json" in submit["responses"]["422"]["content"]
    assert {
        "/designs/{design_id}/gains",
        "/designs/{design_id}/simulations",
        "/analyses",
        "/ready",
    } <= set(spec["paths"])


def test_a_poll_is_small_and_says_whether_there_are_gains(client: TestClient) -> None:
    feasible = client.post("/designs", json=quick()).json()
    blind = quick()
    blind["nodes"] = [{"id": "1", "C": [[0.0]]}, {"id": "2", "C": [[0.0]]}]  # nobody sees the unstable mode
    hopeless = client.post("/designs", json=blind).json()
    assert "problem" not in feasible and feasible["has_gains"] is False
    done = wait_status(client, feasible["id"], "succeeded")
    ended = wait_status(client, hopeless["id"], "succeeded")
    assert (done["has_gains"], ended["has_gains"], ended["outcome"]) == (True, False, "not_detectable")
    problem = client.get(feasible["links"]["problem"]).json()
    assert problem["system"]["A"] == quick()["system"]["A"] and problem["options"]["lyapunov"] == "auto"
    result = client.get(done["links"]["result"]).json()
    assert result["outcome"] == "feasible" and result["gains"]["node_ids"] == ["1", "2"]
    assert result["history"][0]["program"] == "block_diagonal" and result["history"][0]["objective"] > 0
    assert client.get(ended["links"]["result"]).json()["gains"] is None
    only = client.get("/designs", params={"outcome": "not_detectable"}).json()
    assert [item["id"] for item in only["items"]] == [hopeless["id"]]
    assert_problem(client.get("/designs", params={"outcome": "great"}), 422)


def test_the_result_of_an_unfinished_design_is_a_409(client: TestClient) -> None:
    design = client.post("/designs", json=ENDLESS).json()
    body = assert_problem(client.get(f"/designs/{design['id']}/result"), 409)
    assert "has no result" in body["detail"]
    client.post(f"/designs/{design['id']}/cancel")
    wait_status(client, design["id"], "cancelled")
    assert client.get(f"/designs/{design['id']}/result").json()["outcome"] == "cancelled"


def test_full_mode_is_refused_where_it_could_not_finish(make_client) -> None:
    # N·n_x = 9·5 = 45 exceeds the full-Q limit (40); the default (auto) and the scalable mode take it,
    # and the analysis never looks at the option.
    client = make_client()
    nodes = [{"id": str(i), "C": [np.eye(5)[i % 5].tolist()]} for i in range(9)]
    ring = [{"source": str(i), "target": str((i + 1) % 9)} for i in range(9)]
    document = {"system": {"A": (0.5 * np.eye(5)).tolist()}, "nodes": nodes, "edges": ring}
    document["options"] = {"lyapunov": "full"}
    body = assert_problem(client.post("/designs", json=document), 422)
    assert body["errors"][0]["field"] == "options.lyapunov"
    assert "block_diagonal" in body["errors"][0]["message"]
    assert client.post("/analyses", json=document).status_code == 200
    for lyapunov in ("auto", "block_diagonal"):
        document["options"] = {"lyapunov": lyapunov}
        assert client.post("/designs", json=document).status_code == 202
