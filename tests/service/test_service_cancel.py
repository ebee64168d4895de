"""Cancelling a queued and a running design, with a real worker process."""

from __future__ import annotations

import pytest
from service_problems import ENDLESS, quick
from service_support import wait_iterating, wait_status

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL


def test_cancel_a_queued_and_a_running_design(make_client) -> None:
    client = make_client(workers=1)
    running = client.post("/designs", json=ENDLESS).json()["id"]
    wait_iterating(client, running)
    live = client.get(f"/designs/{running}/history").json()
    assert live["status"] == "running" and len(live["iterations"]) >= 2
    queued = client.post("/designs", json=quick()).json()["id"]  # waits: the only worker is busy
    assert client.get(f"/designs/{queued}").json()["status"] == "queued"

    response = client.post(f"/designs/{queued}/cancel")
    assert response.status_code == 200
    assert response.json()["status"] == "cancelled"

    response = client.post(f"/designs/{running}/cancel")
    assert response.status_code == 202
    assert response.json()["status"] == "running" and response.json()["cancel_requested"]
    stopped = wait_status(client, running, "cancelled", "succeeded", "failed")
    assert stopped["status"] == "cancelled" and stopped["outcome"] is None
    assert stopped["message"].startswith("Cancelled after")
    assert client.get(f"/designs/{running}/history").json()["iterations"]

    # The worker is free again and takes the next design; the cancelled one never started.
    after = client.post("/designs", json=quick(a=1.4)).json()["id"]
    assert wait_status(client, after, "succeeded", "failed")["status"] == "succeeded"
    never = client.get(f"/designs/{queued}").json()
    assert never["status"] == "cancelled" and never["started_at"] is None
    assert client.get(f"/designs/{queued}/history").json()["iterations"] == []

    # Cancelling again is harmless; a finished design cannot be cancelled.
    assert client.post(f"/designs/{queued}/cancel").status_code == 200
    refused = client.post(f"/designs/{after}/cancel")
    assert refused.status_code == 409
    assert refused.headers["content-type"].startswith("application/problem+json")
