"""Webhooks against a real server with real workers and a real HTTP receiver: signed to the Standard
Webhooks spec (verified with its reference library), retried with the same webhook-id, disabled by a
410, refused for addresses they may not reach, private to their API key, and delivered from the
outbox after a restart."""

from __future__ import annotations

import json
import random
import threading
from collections.abc import Iterator
from datetime import UTC, datetime
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from ipaddress import ip_address, ip_network
from pathlib import Path
from typing import Any

import httpx
import pytest
from service_problems import quick
from service_support import Server, free_port, wait_for, wait_status
from standardwebhooks import Webhook

from dse_engine import paper_document
from service.webhooks.addresses import AddressPolicy, Refused
from service.webhooks.delivery import backoff, retry_after

KEYS = "key-one,key-two"
FAST_WEBHOOKS = {"webhook_allowed_hosts": "127.0.0.1", "webhook_backoff_seconds": 0.2, "webhook_poll_seconds": 0.1}


class Receiver:
    """An HTTP server on loopback that records every request; ``answers[path]`` lists the statuses of
    its first requests (200 after them)."""

    def __init__(self, port: int | None = None):
        self.requests: list[dict[str, Any]] = []
        self.answers: dict[str, list[int]] = {}
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers["content-length"]))
                receiver.requests.append({"path": self.path, "headers": dict(self.headers), "body": body})
                script = receiver.answers.get(self.path, [])
                self.send_response(script.pop(0) if script else 200)
                self.send_header("content-length", "0")
                self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", port or free_port()), Handler)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def at(self, path: str) -> list[dict[str, Any]]:
        return [request for request in self.requests if request["path"] == path]

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture(scope="module")
def receiver() -> Iterator[Receiver]:
    receiver = Receiver()
    yield receiver
    receiver.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One server for the module: webhooks to 127.0.0.1 allowed, two API keys."""
    folder = tmp_path_factory.mktemp("webhooks")
    server = Server(f"sqlite:///{folder / 'dse.db'}", folder / "server.log", workers=1, api_keys=KEYS, **FAST_WEBHOOKS)
    yield server
    server.stop()


def as_key(server: Server, key: str) -> httpx.Client:
    return httpx.Client(base_url=server.base_url, timeout=30, headers={"Authorization": f"Bearer {key}"})


def register(client: httpx.Client, url: str, events: list[str] | None = None, **fields: Any) -> dict[str, Any]:
    response = client.post("/webhooks", json={"url": url, "events": events or ["design.finished"], **fields})
    assert response.status_code == 201, response.text
    return response.json()


def deliveries(client: httpx.Client, endpoint_id: int) -> list[dict[str, Any]]:
    response = client.get(f"/webhooks/{endpoint_id}/deliveries")
    assert response.status_code == 200, response.text
    return response.json()["items"]


def verified(secret: str, request: dict[str, Any]) -> dict[str, Any]:
    """The body, once the reference library has checked its signature and timestamp."""
    return Webhook(secret).verify(request["body"], request["headers"])


@pytest.mark.slow  # the paper's G_b
def test_a_finished_design_is_delivered_signed_and_a_failed_attempt_is_retried_with_the_same_id(
    server: Server, receiver: Receiver
) -> None:
    endpoint = register(server.client, receiver.url("/retried"))
    assert endpoint["secret"].startswith("whsec_") and len(endpoint["secret"]) >= 6 + 32
    other = register(as_key(server, "key-two"), receiver.url("/other-key"))
    receiver.answers["/retried"] = [500]

    design = server.client.post("/designs", json=paper_document("gb")).json()
    ended = wait_status(server.client, design["id"], "succeeded", "failed")
    assert ended["status"] == "succeeded" and ended["outcome"] == "feasible"
    first, second = wait_for(
        lambda: receiver.at("/retried")[:2] if len(receiver.at("/retried")) >= 2 else None, "a retry"
    )

    assert first["headers"]["webhook-id"] == second["headers"]["webhook-id"]
    assert first["headers"]["webhook-id"].startswith("msg_")
    for request in (first, second):
        message = verified(endpoint["secret"], request)
        assert message["type"] == "design.finished"
        assert datetime.fromisoformat(message["timestamp"]).tzinfo is not None
        data = message["data"]
        assert (data["id"], data["status"], data["outcome"]) == (design["id"], "succeeded", "feasible")
        assert data["links"]["gains"] == f"/designs/{design['id']}/gains"
    with pytest.raises(Exception, match="signature"):
        Webhook(other["secret"]).verify(second["body"], second["headers"])

    def delivered() -> list[dict[str, Any]] | None:
        items = deliveries(server.client, endpoint["id"])
        return items if items and items[0]["status"] == "delivered" else None

    (delivery,) = wait_for(delivered, "the delivery to be recorded")
    assert delivery["id"] == first["headers"]["webhook-id"] and delivery["type"] == "design.finished"
    assert [attempt["status_code"] for attempt in delivery["attempts"]] == [500, 200]
    assert delivery["attempts"][0]["next_retry_at"] is not None and delivery["attempts"][1]["next_retry_at"] is None
    assert delivery["finished_at"] is not None
    # The design was key-one's: key-two's endpoint has no message of it, and never will (the outbox is written
    # in the transaction that ended the design).
    assert deliveries(as_key(server, "key-two"), other["id"]) == [] and receiver.at("/other-key") == []


def test_a_410_fails_the_message_and_disables_the_endpoint(server: Server, receiver: Receiver) -> None:
    receiver.answers["/gone"] = [410]
    endpoint = register(server.client, receiver.url("/gone"))
    design = server.client.post("/designs", json=quick()).json()
    wait_status(server.client, design["id"], "succeeded")

    def failed() -> list[dict[str, Any]] | None:
        items = deliveries(server.client, endpoint["id"])
        return items if items and items[0]["status"] == "failed" else None

    (delivery,) = wait_for(failed, "the message to fail")
    assert [attempt["status_code"] for attempt in delivery["attempts"]] == [410]
    assert "410" in delivery["error"]
    now = server.client.get(f"/webhooks/{endpoint['id']}").json()
    assert now["enabled"] is False and "410 Gone" in now["disabled_reason"]

    later = server.client.post("/designs", json=quick(1.1)).json()
    wait_status(server.client, later["id"], "succeeded")
    assert len(deliveries(server.client, endpoint["id"])) == 1  # a disabled endpoint gets no new messages
    assert len(receiver.at("/gone")) == 1


def test_a_finished_study_is_delivered_once(server: Server, receiver: Receiver) -> None:
    endpoint = register(server.client, receiver.url("/studies"), ["study.finished"])
    study = server.client.post("/studies", json={"problem": quick(), "changes": ["remove_edge"]}).json()
    (request,) = wait_for(lambda: receiver.at("/studies") or None, "the study's message")
    message = verified(endpoint["secret"], request)
    assert message["type"] == "study.finished"
    finished = server.client.get(f"/studies/{study['id']}").json()
    assert finished["status"] == "succeeded"
    # the message's links are the study document's own
    assert message["data"] == {"id": study["id"], "status": "succeeded", "links": finished["links"]}
    assert len(deliveries(server.client, endpoint["id"])) == 1  # not one per design of the study


def test_a_studys_designs_send_design_finished_only_to_the_endpoints_that_ask_for_them(
    server: Server, receiver: Receiver
) -> None:
    default = register(server.client, receiver.url("/own-designs"))
    every = register(server.client, receiver.url("/every-design"), study_designs=True)
    assert (default["study_designs"], every["study_designs"]) == (False, True)
    study = server.client.post("/studies", json={"problem": quick(), "changes": ["remove_edge"]}).json()

    def study_ended() -> dict[str, Any] | None:
        document = server.client.get(f"/studies/{study['id']}").json()
        return document if document["status"] == "succeeded" else None

    finished = wait_for(study_ended, "the study")
    design = server.client.post("/designs", json=quick(1.3)).json()
    wait_status(server.client, design["id"], "succeeded")

    # every message is in the outbox once its design has ended: one of the lone design for the default endpoint
    (request,) = wait_for(lambda: receiver.at("/own-designs") or None, "the design's message")
    assert verified(default["secret"], request)["data"]["id"] == design["id"]
    assert len(deliveries(server.client, default["id"])) == 1
    # and one per design for the other: the study's base problem, each candidate, the lone design
    expected = finished["progress"]["total"] + 2
    sent = wait_for(lambda: len(receiver.at("/every-design")) == expected and receiver.at("/every-design"), "all")
    ids = sorted(verified(every["secret"], request)["data"]["id"] for request in sent)
    assert len(set(ids)) == expected == len(deliveries(server.client, every["id"])) and ids[-1] == design["id"]

    refused = server.client.post(
        "/webhooks", json={"url": receiver.url("/x"), "events": ["study.finished"], "study_designs": True}
    )
    assert refused.status_code == 422 and [e["field"] for e in refused.json()["errors"]] == ["study_designs"]


def refusal(response: httpx.Response) -> str:
    assert response.status_code == 422, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    (error,) = response.json()["errors"]
    assert error["field"] == "url"
    return error["message"]


@pytest.mark.parametrize(
    ("url", "reason"),
    [
        ("http://169.254.169.254/latest/meta-data/", "not one of DSE_WEBHOOK_ALLOWED_HOSTS"),
        ("https://example.com/hook", "not one of DSE_WEBHOOK_ALLOWED_HOSTS"),
        ("http://localhost:9/hook", "not one of DSE_WEBHOOK_ALLOWED_HOSTS"),
        ("ftp://127.0.0.1/hook", "http:// or https://"),
        ("http://user:pw@127.0.0.1/hook", "credentials"),
        ("127.0.0.1/hook", "http:// or https://"),
    ],
)
def test_urls_that_webhooks_may_not_reach_are_422_naming_url(server: Server, url: str, reason: str) -> None:
    assert reason in refusal(server.client.post("/webhooks", json={"url": url, "events": ["design.finished"]}))


def test_webhooks_are_off_by_default(make_client: Any) -> None:
    client = make_client()
    message = refusal(client.post("/webhooks", json={"url": "https://example.com/", "events": ["design.finished"]}))
    assert "webhooks are off" in message and "DSE_WEBHOOK_ALLOWED_HOSTS" in message


def test_an_endpoint_is_seen_and_deleted_only_with_the_key_that_made_it(server: Server, receiver: Receiver) -> None:
    mine, theirs = server.client, as_key(server, "key-two")
    endpoint = register(mine, receiver.url("/private"), ["design.finished", "study.finished"])
    path = f"/webhooks/{endpoint['id']}"
    listed = mine.get("/webhooks").json()["items"]
    assert endpoint["id"] in [item["id"] for item in listed]
    assert all("secret" not in item for item in listed) and "secret" not in mine.get(path).json()
    assert endpoint["id"] not in [item["id"] for item in theirs.get("/webhooks").json()["items"]]
    for response in (theirs.get(path), theirs.get(f"{path}/deliveries"), theirs.delete(path)):
        assert response.status_code == 404
    assert mine.delete(path).status_code == 204
    assert mine.get(path).status_code == 404 and mine.delete(path).status_code == 404
    assert httpx.get(f"{server.base_url}/webhooks").status_code == 401


@pytest.mark.both_databases
def test_a_message_written_before_a_crash_is_delivered_after_the_restart(start_server: Any, tmp_path: Path) -> None:
    receiver = Receiver()
    try:
        # The first server's loop looks once, at its start, and then not for an hour.
        first = start_server(**{**FAST_WEBHOOKS, "webhook_poll_seconds": 3600})
        endpoint = register(first.client, receiver.url("/after-restart"))
        design = first.client.post("/designs", json=quick()).json()
        wait_status(first.client, design["id"], "succeeded")
        (pending,) = deliveries(first.client, endpoint["id"])
        assert pending["status"] == "pending" and pending["attempts"] == []
        first.kill()  # SIGKILL: no shutdown code runs
        assert receiver.requests == []

        second = start_server(**FAST_WEBHOOKS)
        (request,) = wait_for(lambda: receiver.at("/after-restart") or None, "the message after the restart")
        assert request["headers"]["webhook-id"] == pending["id"]
        assert verified(endpoint["secret"], request)["data"]["id"] == design["id"]
        wait_for(lambda: deliveries(second.client, endpoint["id"])[0]["status"] == "delivered", "the delivery")
    finally:
        receiver.close()


# The pieces, without a server


def test_a_listed_name_must_resolve_to_global_addresses_unless_its_network_is_listed() -> None:
    policy = AddressPolicy(frozenset({"hooks.example", "127.0.0.1"}), ())
    policy.check("hooks.example", [ip_address("93.184.215.14")])
    policy.check("127.0.0.1", [ip_address("127.0.0.1")])  # a listed literal address is the operator's choice
    for address in ("127.0.0.1", "169.254.169.254", "10.0.0.7", "fe80::1", "fc00::1", "100.64.0.1"):
        with pytest.raises(Refused, match="DSE_WEBHOOK_ALLOWED_NETWORKS"):
            policy.check("hooks.example", [ip_address("93.184.215.14"), ip_address(address)])
    AddressPolicy(policy.hosts, (ip_network("10.0.0.0/8"),)).check("hooks.example", [ip_address("10.0.0.7")])
    with pytest.raises(Refused, match="no address"):
        policy.check("hooks.example", [])


def test_localhost_by_name_is_refused_at_registration_unless_loopback_is_listed() -> None:
    policy = AddressPolicy(frozenset({"localhost"}), ())
    target = policy.target("http://localhost:8080/hook")
    with pytest.raises(Refused, match="loopback"):
        policy.resolve_now(target)
    allowed = AddressPolicy(policy.hosts, (ip_network("127.0.0.0/8"), ip_network("::1/128")))
    assert all(address.is_loopback for address in allowed.resolve_now(target))


def test_retry_after_in_seconds_or_as_an_http_date_and_the_backoff_doubles_with_jitter() -> None:
    now = datetime(2026, 12, 1, 12, 0, 0, tzinfo=UTC)
    assert retry_after("120", now) == 120
    assert retry_after("Tue, 01 Dec 2026 12:00:30 GMT", now) == 30
    assert retry_after("Tue, 01 Dec 2026 11:00:00 GMT", now) == 0
    assert retry_after("soon", now) is None and retry_after(None, now) is None
    rng = random.Random(7)
    for number in range(1, 8):
        delay = backoff(number, 5.0, 60.0, rng)
        assert min(60.0, 5.0 * 2 ** (number - 1)) / 2 <= delay <= min(60.0, 5.0 * 2 ** (number - 1))


def test_the_signature_is_the_reference_librarys() -> None:
    from service.webhooks import signing

    secret = signing.new_secret()
    body = json.dumps({"type": "design.finished"}).encode()
    timestamp = int(datetime.now(UTC).timestamp())
    headers = signing.headers(secret, "msg_1", timestamp, body)
    assert Webhook(secret).sign("msg_1", datetime.fromtimestamp(timestamp, UTC), body) == headers["webhook-signature"]
    assert Webhook(secret).verify(body, headers) == {"type": "design.finished"}
