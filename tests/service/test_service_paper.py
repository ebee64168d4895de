"""The paper's G_b example end to end over HTTP, as a pipeline would drive it."""

from __future__ import annotations

import pytest
from service_support import wait_status

from dse_engine import paper_document


@pytest.mark.slow
def test_paper_gb_designed_verified_and_simulated(start_server) -> None:
    server = start_server(workers=2)
    client = server.client
    submitted = client.post("/designs", json=paper_document("gb"), headers={"Idempotency-Key": "gb"})
    assert submitted.status_code == 202
    location = submitted.headers["location"]

    done = wait_status(client, submitted.json()["id"], "succeeded", "failed")
    assert done["status"] == "succeeded" and done["outcome"] == "feasible", done
    assert client.get(location).json()["progress"]["spectral_radius"] < 1

    gains = client.get(f"{location}/gains").json()
    assert gains["node_ids"] == ["1", "2", "3", "4", "5"]
    assert gains["verification"]["passed"] and gains["verification"]["spectral_radius"] < 1
    assert len(gains["M"]) == len(paper_document("gb")["edges"])

    simulation = client.post(f"{location}/simulations", json={"steps": 100, "seed": 0}).json()
    norms = simulation["error_norms"]
    assert set(norms) == set(gains["node_ids"])
    start = max(values[0] for values in norms.values())
    end = max(values[-1] for values in norms.values())
    assert start > 0.1 and end < 1e-8 * start
