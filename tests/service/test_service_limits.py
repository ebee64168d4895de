"""Documented limits: request body size (413), simulation steps and problem sizes
(422), unfinished designs per client (429); every refusal is problem+json and the
server keeps serving afterwards. A design runs under the limits it was submitted
under, whichever worker runs it. Runs on SQLite and on PostgreSQL."""

from __future__ import annotations

import json
import pickle

import pytest
from service_problems import ENDLESS, quick
from service_support import wait_iterating, wait_status
from test_service_api import assert_problem

from dse_engine import DesignLimits, ProblemDocument, StochasticLimits
from dse_engine.simulation.deterministic import MAX_STEPS
from service.config import Settings
from service.db.database import Database
from service.db.types import utc_now
from service.jobs import remote
from service.store.repository import DesignStore

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL


def test_an_oversized_body_is_refused_with_413_and_the_server_keeps_serving(make_client) -> None:
    client = make_client(max_body_bytes=2_000)
    big = {**quick(), "nodes": [{"id": str(k), "C": [[1.0]]} for k in range(200)]}
    body = assert_problem(client.post("/designs", json=big), 413)
    assert "2000 bytes" in body["detail"] and "DSE_MAX_BODY_BYTES" in body["detail"]

    # Without Content-Length (chunked), the limit holds as the bytes arrive.
    data = json.dumps(big).encode()
    chunked = client.post(
        "/analyses",
        content=(data[i : i + 500] for i in range(0, len(data), 500)),
        headers={"content-type": "application/json"},
    )
    assert_problem(chunked, 413)

    assert client.get("/health").status_code == 200
    accepted = client.post("/designs", json=quick())
    assert accepted.status_code == 202
    assert wait_status(client, accepted.json()["id"], "succeeded", "failed")["status"] == "succeeded"


def test_problem_size_limits_name_the_field(make_client) -> None:
    cases = {
        "max_nodes": (1, "nodes"),
        "max_edges": (1, "edges"),
        "max_outputs_per_node": (0, "nodes[0].C"),
        "max_stacked_states": (1, "nodes"),
    }
    for setting, (value, field) in cases.items():
        client = make_client(**{setting: value})
        body = assert_problem(client.post("/designs", json=quick()), 422)
        assert any(error["field"].startswith(field) for error in body["errors"]), (setting, body)
        assert client.post("/analyses", json=quick()).status_code == 422
        assert client.get("/health").status_code == 200


def test_simulation_steps_are_limited(make_client) -> None:
    client = make_client(max_simulation_steps=50)
    design_id = client.post("/designs", json=quick()).json()["id"]
    wait_status(client, design_id, "succeeded")
    url = f"/designs/{design_id}/simulations"
    body = assert_problem(client.post(url, json={"steps": 51}), 422)
    assert body["errors"][0]["field"] == "steps"
    assert client.post(url, json={"steps": 50}).status_code == 200


def test_the_step_limit_is_the_engines_and_the_environment_may_raise_it(make_client, monkeypatch) -> None:
    monkeypatch.delenv("DSE_MAX_SIMULATION_STEPS", raising=False)
    assert Settings().max_simulation_steps == MAX_STEPS == StochasticLimits().max_steps  # as `dse simulate`'s
    monkeypatch.setenv("DSE_MAX_SIMULATION_STEPS", str(MAX_STEPS + 5))
    raised = Settings()
    assert raised.max_simulation_steps == raised.stochastic_limits.max_steps == MAX_STEPS + 5
    client = make_client(max_simulation_steps=raised.max_simulation_steps)
    design_id = client.post("/designs", json=quick()).json()["id"]
    wait_status(client, design_id, "succeeded")
    url = f"/designs/{design_id}/simulations"
    assert len(client.post(url, json={"steps": MAX_STEPS + 5}).json()["error_norms"]["1"]) == MAX_STEPS + 6
    body = assert_problem(client.post(url, json={"steps": MAX_STEPS + 6}), 422)
    assert body["errors"][0]["field"] == "steps" and str(MAX_STEPS + 5) in body["errors"][0]["message"]


def test_unfinished_designs_per_client_are_limited(make_client) -> None:
    client = make_client(max_queued_per_client=2, workers=1)
    running = client.post("/designs", json=ENDLESS).json()["id"]
    wait_iterating(client, running)
    waiting = client.post("/designs", json=quick(), headers={"Idempotency-Key": "k1"})
    assert waiting.status_code == 202

    refused = client.post("/designs", json=quick(a=1.3))
    body = assert_problem(refused, 429)
    assert "2 designs queued or running" in body["detail"]
    assert int(refused.headers["retry-after"]) >= 1
    # A retry of an accepted submission is not a new design: it is answered, not refused.
    assert client.post("/designs", json=quick(), headers={"Idempotency-Key": "k1"}).status_code == 202

    client.post(f"/designs/{running}/cancel")
    wait_status(client, running, "cancelled")
    assert client.post("/designs", json=quick(a=1.3)).status_code == 202
    assert client.get("/designs").json()["total"] == 3


def _programs(client, design_id: int) -> list[str]:
    return [row["program"] for row in client.get(f"/designs/{design_id}/history").json()["iterations"]]


def test_a_design_routes_under_the_limits_it_was_submitted_under(make_client, database: Database) -> None:
    """Under DSE_MAX_BLOCK_DIAGONAL_STACKED_STATES = 1, ``auto`` designs quick() (N·n_x = 2) with the
    factor-width certificate; under the engine's defaults, with the block-diagonal SDP. A worker process
    is given only the database's URL: the limits travel with the design, so a worker of a server
    configured otherwise runs it as the server that accepted it would have."""
    low = make_client(max_block_diagonal_stacked_states=1, workers=1)
    # Keeps low's only worker busy (full Q: not routed by that limit), so that another server's worker runs the next.
    busy = low.post("/designs", json={**ENDLESS, "options": {**ENDLESS["options"], "lyapunov": "full"}}).json()["id"]
    wait_iterating(low, busy)
    routed = low.post("/designs", json=quick()).json()["id"]

    default = make_client(workers=1)  # the engine's default limits
    done = wait_status(default, routed, "succeeded")
    assert done["outcome"] == "feasible" and done["certificate"]["lyapunov"] == "factor_width"
    assert _programs(default, routed) == ["factor_width"]
    designs = DesignStore(database)
    assert designs.get(routed).worker_id != designs.get(busy).worker_id  # run by the default server's worker

    control = default.post("/designs", json=quick()).json()["id"]
    assert wait_status(default, control, "succeeded")["certificate"]["lyapunov"] == "block_diagonal"
    assert _programs(default, control) == ["block_diagonal"]
    low.post(f"/designs/{busy}/cancel")
    wait_status(low, busy, "cancelled")


def test_the_limits_travel_with_a_claim_to_a_dask_task(database: Database, database_url: str) -> None:
    """The Dask backend pickles the claim to the task, which opens its own connection: the claim carries the
    design's limits, so the task routes as the server that accepted the design."""
    designs = DesignStore(database)
    document = ProblemDocument.model_validate(quick())
    limits = DesignLimits(max_block_diagonal_stacked_states=1)
    design_id = designs.submit(document, None, utc_now(), limits=limits).design.id
    claim = pickle.loads(pickle.dumps(designs.claim_next("dask-dispatch-token", utc_now())))
    assert claim.limits["max_block_diagonal_stacked_states"] == 1
    assert remote.run_design(database_url, claim, 0.25) == remote.DONE
    design, history = designs.history(design_id)
    assert design.certificate["lyapunov"] == "factor_width"
    assert [row.record.program for row in history] == ["factor_width"]
