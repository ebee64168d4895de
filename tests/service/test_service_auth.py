"""Optional API keys: every endpoint but /health needs one, and a key sees only the
designs it submitted; the database keeps the key's SHA-256, never the key.
Runs on SQLite and on PostgreSQL."""

from __future__ import annotations

import hashlib

import pytest
from fastapi.testclient import TestClient
from service_problems import ENDLESS, quick
from service_support import wait_for, wait_iterating, wait_status
from sqlalchemy import select
from test_service_api import assert_problem

from service.db.database import Database
from service.db.models import Design

pytestmark = pytest.mark.both_databases  # every test here runs on SQLite and on PostgreSQL

ALPHA, BETA = "alpha-0123456789", "beta-9876543210"


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


@pytest.fixture
def client(make_client) -> TestClient:
    return make_client(api_keys=f"{ALPHA}, {BETA}")


def test_every_endpoint_but_health_needs_a_key(client: TestClient) -> None:
    assert client.get("/health").json() == {"status": "ok"}
    for headers in ({}, bearer("wrong"), {"Authorization": f"Basic {ALPHA}"}, bearer(ALPHA + "x")):
        for method, path in [
            ("GET", "/designs"),
            ("POST", "/designs"),
            ("GET", "/designs/1"),
            ("GET", "/designs/1/gains"),
            ("GET", "/designs/1/history"),
            ("POST", "/designs/1/cancel"),
            ("POST", "/designs/1/simulations"),
            ("POST", "/analyses"),
            ("GET", "/ready"),
        ]:
            response = client.request(method, path, headers=headers, json=quick())
            assert_problem(response, 401)
            assert response.headers["www-authenticate"] == "Bearer"
    wait_for(lambda: client.get("/ready", headers=bearer(BETA)).status_code == 200, "/ready with a key")
    assert client.post("/analyses", headers=bearer(ALPHA), json=quick()).status_code == 200


def test_a_key_sees_only_its_own_designs(client: TestClient, database: Database) -> None:
    mine = client.post("/designs", json=quick(), headers=bearer(ALPHA)).json()["id"]
    assert wait_status(_Keyed(client, ALPHA), mine, "succeeded")["outcome"] == "feasible"

    for method, path in [
        ("GET", f"/designs/{mine}"),
        ("GET", f"/designs/{mine}/gains"),
        ("GET", f"/designs/{mine}/history"),
        ("POST", f"/designs/{mine}/cancel"),
        ("POST", f"/designs/{mine}/simulations"),
    ]:
        body = {"steps": 3} if path.endswith("simulations") else None
        assert_problem(client.request(method, path, headers=bearer(BETA), json=body), 404)
        assert client.request(method, path, headers=bearer(ALPHA), json=body).status_code in (200, 409)
    assert client.get("/designs", headers=bearer(BETA)).json()["total"] == 0
    assert [item["id"] for item in client.get("/designs", headers=bearer(ALPHA)).json()["items"]] == [mine]

    with database.reading() as session:
        row = session.scalars(select(Design).where(Design.id == mine)).one()
    assert row.owner == hashlib.sha256(ALPHA.encode()).hexdigest()
    assert all(ALPHA not in str(getattr(row, column.key)) for column in Design.__table__.columns)


def test_idempotency_keys_and_queue_limits_are_per_api_key(make_client) -> None:
    client = make_client(api_keys=f"{ALPHA},{BETA}", max_queued_per_client=1, workers=1)
    first = client.post("/designs", json=quick(), headers={**bearer(ALPHA), "Idempotency-Key": "run-1"})
    assert first.status_code == 202
    # Beta reusing alpha's Idempotency-Key learns nothing about alpha's design.
    reused = assert_problem(
        client.post("/designs", json=quick(), headers={**bearer(BETA), "Idempotency-Key": "run-1"}), 422
    )
    assert "another client" in reused["detail"] and f"design {first.json()['id']}" not in reused["detail"]

    running = client.post("/designs", json=ENDLESS, headers=bearer(BETA)).json()["id"]
    wait_iterating(_Keyed(client, BETA), running)
    assert_problem(client.post("/designs", json=quick(a=1.3), headers=bearer(BETA)), 429)
    wait_status(_Keyed(client, ALPHA), first.json()["id"], "succeeded")
    assert client.post("/designs", json=quick(a=1.3), headers=bearer(ALPHA)).status_code == 202
    client.post(f"/designs/{running}/cancel", headers=bearer(BETA))


class _Keyed:
    """A client that sends one key with every GET, for the waiting helpers."""

    def __init__(self, client: TestClient, key: str):
        self._client = client
        self._headers = bearer(key)

    def get(self, url: str):
        return self._client.get(url, headers=self._headers)
