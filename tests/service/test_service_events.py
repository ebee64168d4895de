"""GET /designs/{id}/events and GET /studies/{id}/events: server-sent events from the real server
(`dse serve` in a subprocess, one worker, a temporary SQLite file), read with httpx streaming."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from service_problems import ENDLESS, quick
from service_support import PATIENCE, Server, wait_iterating

from dse_engine import paper_document

KEYS = "events-key,other-key"
FINAL = {"succeeded", "failed", "cancelled"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory: Path = tmp_path_factory.mktemp("events")
    server = Server(
        f"sqlite:///{directory / 'dse.db'}",
        directory / "server.log",
        workers=1,
        api_keys=KEYS,
        events_poll_seconds=0.05,
        events_keepalive_seconds=0.2,
    )
    yield server
    server.stop()


def parse(lines: Iterator[str], comments: list[str] | None = None, until: int | None = None) -> list[dict[str, Any]]:
    """SSE (the WHATWG format, as EventSource reads it): fields up to a blank line make an event."""
    events: list[dict[str, Any]] = []
    fields: dict[str, str] = {}
    for line in lines:
        if line == "":
            if "data" in fields:
                events.append({"id": int(fields["id"]), "event": fields["event"], "data": json.loads(fields["data"])})
                if until is not None and len(events) == until:
                    break
            fields = {}
        elif line.startswith(":"):
            if comments is not None:
                comments.append(line)
        else:
            name, _, value = line.partition(":")
            fields[name] = value.removeprefix(" ")
    return events


def read(client: httpx.Client, path: str, **headers: str) -> list[dict[str, Any]]:
    with client.stream("GET", path, headers=headers, timeout=PATIENCE) as response:
        assert response.status_code == 200, response.read()
        assert response.headers["content-type"].startswith("text/event-stream")
        assert response.headers["cache-control"] == "no-cache"
        return parse(response.iter_lines())


def test_a_design_streams_its_history_and_status_and_resumes_after_last_event_id(server: Server) -> None:
    design = server.client.post("/designs", json=paper_document("gb")).json()
    path = f"/designs/{design['id']}/events"
    events = read(server.client, path)  # from submission to the end: the stream closes by itself

    ids = [event["id"] for event in events]
    assert ids == sorted(set(ids)), "event ids increase"
    detail = server.client.get(f"/designs/{design['id']}").json()
    history = server.client.get(f"/designs/{design['id']}/history").json()["iterations"]
    # The rows of the last attempt follow its last status before the final one (a requeued run starts anew).
    start = max(i for i, event in enumerate(events) if event["event"] == "status" and event is not events[-1])
    assert [event["data"] for event in events[start:] if event["event"] == "iteration"] == history
    statuses = [event["data"] for event in events if event["event"] == "status"]
    assert events[-1]["event"] == "status" and statuses[-1]["status"] == detail["status"] == "succeeded"
    assert statuses[-1]["outcome"] == detail["outcome"] and statuses[-1]["attempt"] == detail["attempt"] == 1
    assert statuses[-1]["id"] == design["id"] and statuses[-1]["has_gains"] is True
    assert [s["status"] for s in statuses[:-1]] in ([], ["queued"], ["running"], ["queued", "running"])

    middle = events[len(events) // 2]
    later = read(server.client, path, **{"Last-Event-ID": str(middle["id"])})
    assert later == [event for event in events if event["id"] > middle["id"]] and later

    # A finished design: its history and final status at once, with the ids they had while it ran.
    replayed = read(server.client, path)
    assert replayed == [event for event in events[start:] if event["event"] == "iteration"] + [events[-1]]
    assert read(server.client, path, **{"Last-Event-ID": str(events[-1]["id"])}) == []


def test_a_waiting_stream_keeps_alive_and_ends_when_the_design_is_cancelled(server: Server) -> None:
    busy = server.client.post("/designs", json=ENDLESS).json()
    wait_iterating(server.client, busy["id"])
    waiting = server.client.post("/designs", json=quick()).json()  # queued behind the one worker
    comments: list[str] = []
    with server.client.stream("GET", f"/designs/{waiting['id']}/events", timeout=PATIENCE) as response:
        lines = response.iter_lines()
        (first,) = parse(lines, until=1)
        assert first["event"] == "status" and first["data"]["status"] == "queued"
        while not comments:  # nothing happens to a queued design: the stream sends keep-alive comments
            parse(iter([next(lines)]), comments)
        assert server.client.post(f"/designs/{waiting['id']}/cancel").status_code == 200
        rest = parse(lines)
    assert comments[0] == ": keep-alive"
    assert [(event["event"], event["data"]["status"]) for event in rest] == [("status", "cancelled")]
    assert rest[0]["id"] > first["id"]
    server.client.post(f"/designs/{busy['id']}/cancel")


def test_another_key_gets_404_and_a_bad_last_event_id_is_named(server: Server) -> None:
    design = server.client.post("/designs", json=quick()).json()
    other = {"Authorization": "Bearer other-key"}
    assert server.client.get(f"/designs/{design['id']}/events", headers=other).status_code == 404
    assert server.client.get("/designs/999999/events").status_code == 404
    bad = server.client.get(f"/designs/{design['id']}/events", headers={"Last-Event-ID": "soon"})
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "header.last-event-id"


def test_a_study_streams_each_design_that_ends_and_its_status(server: Server) -> None:
    study = server.client.post("/studies", json={"problem": quick(), "changes": ["remove_edge"]}).json()
    assert study["links"]["events"] == f"/studies/{study['id']}/events"
    path = f"/studies/{study['id']}/events"
    events = read(server.client, path)
    ids = [event["id"] for event in events]
    assert ids == sorted(set(ids))
    finished = server.client.get(f"/studies/{study['id']}").json()
    designs = server.client.get("/designs", params={"study_id": study["id"]}).json()["items"]
    ended = [event["data"] for event in events if event["event"] == "design"]
    assert sorted(data["id"] for data in ended) == sorted(design["id"] for design in designs) and len(designs) == 3
    assert all(data["status"] in FINAL for data in ended)
    assert [data["change"] is None for data in ended].count(True) == 1  # the base problem's design
    assert events[-1]["event"] == "status" and events[-1]["data"]["status"] == finished["status"] == "succeeded"
    assert events[-1]["data"]["finished"] == events[-1]["data"]["designs"] == 3
    other = {"Authorization": "Bearer other-key"}
    assert server.client.get(path, headers=other).status_code == 404
    later = read(server.client, path, **{"Last-Event-ID": str(events[-3]["id"])})
    assert later == events[-2:]
