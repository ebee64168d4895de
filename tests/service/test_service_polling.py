"""What polls get against the real server (`dse serve` in a subprocess, one worker, a temporary
SQLite file): ETag and 304, Retry-After, Link headers and the list filters, the design's links,
and the OpenAPI links from a 202 to every operation that takes its id."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from service_problems import quick
from service_support import Server, wait_for, wait_status

RETRY_AFTER = 3


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory: Path = tmp_path_factory.mktemp("polling")
    server = Server(
        f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1, retry_after_seconds=RETRY_AFTER
    )
    yield server
    server.stop()


def links(header: str) -> dict[str, str]:
    """RFC 8288 ``<target>; rel="name"`` entries, by relation."""
    return {rel: target for target, rel in re.findall(r'<([^>]*)>;\s*rel="([^"]+)"', header)}


def test_etag_gives_304_until_the_design_changes_and_retry_after_only_while_unfinished(server: Server) -> None:
    client = server.client
    submitted = client.post("/designs", json=quick())
    assert submitted.status_code == 202 and submitted.headers["retry-after"] == str(RETRY_AFTER)
    design_id = submitted.json()["id"]
    first = client.get(f"/designs/{design_id}")
    done = wait_status(client, design_id, "succeeded")
    if first.json()["status"] != "succeeded":
        assert first.headers["retry-after"] == str(RETRY_AFTER)
        changed = client.get(f"/designs/{design_id}", headers={"If-None-Match": first.headers["etag"]})
        assert changed.status_code == 200 and changed.headers["etag"] != first.headers["etag"]

    final = client.get(f"/designs/{design_id}")
    assert final.json() == done and "retry-after" not in final.headers
    etag = final.headers["etag"]
    assert re.fullmatch(r'"[0-9a-f]{32}"', etag)
    for sent in (etag, f"W/{etag}", f'"other", {etag}', "*"):
        unchanged = client.get(f"/designs/{design_id}", headers={"If-None-Match": sent})
        assert unchanged.status_code == 304 and unchanged.content == b"" and unchanged.headers["etag"] == etag
    assert client.get(f"/designs/{design_id}", headers={"If-None-Match": '"other"'}).status_code == 200

    result = client.get(f"/designs/{design_id}/result")
    assert result.status_code == 200 and result.json()["outcome"] == "feasible"
    again = client.get(f"/designs/{design_id}/result", headers={"If-None-Match": result.headers["etag"]})
    assert again.status_code == 304 and again.content == b""


def test_a_study_says_when_to_poll_again(server: Server) -> None:
    submitted = server.client.post("/studies", json={"problem": quick(), "changes": ["remove_edge"]})
    assert submitted.status_code == 202 and submitted.headers["retry-after"] == str(RETRY_AFTER)
    study_id = submitted.json()["id"]

    def ended() -> bool:
        response = server.client.get(f"/studies/{study_id}")
        if response.json()["status"] in ("queued", "running"):
            assert response.headers["retry-after"] == str(RETRY_AFTER)
            return False
        assert "retry-after" not in response.headers
        return True

    wait_for(ended, f"study {study_id} to end")
    designs = server.client.get("/designs", params={"study_id": study_id}).json()
    assert designs["total"] == 3 and all(item["status"] == "succeeded" for item in designs["items"])


def test_lists_link_their_pages_and_filter_by_key_study_and_creation_time(server: Server) -> None:
    client = server.client
    made = [
        client.post("/designs", json=quick(1.1 + i / 10), headers={"Idempotency-Key": f"poll-{i}"}) for i in range(5)
    ]
    ids = [response.json()["id"] for response in made]
    for design_id in ids:
        wait_status(client, design_id, "succeeded")

    keyed = client.get("/designs", params={"idempotency_key": "poll-3"}).json()
    assert [item["id"] for item in keyed["items"]] == [ids[3]] and keyed["total"] == 1
    created = [client.get(f"/designs/{design_id}").json()["created_at"] for design_id in ids]
    window = {"created_after": created[0], "created_before": created[4]}
    between = client.get("/designs", params=window).json()
    assert [item["id"] for item in between["items"]] == ids[3:0:-1]
    naive = client.get("/designs", params={"created_after": created[3].removesuffix("Z")}).json()  # UTC
    assert ids[4] in [item["id"] for item in naive["items"]] and ids[3] not in [item["id"] for item in naive["items"]]

    total = client.get("/designs").json()["total"]
    first = client.get("/designs", params={"limit": 2, "status": "succeeded"})
    assert set(links(first.headers["link"])) == {"next"}
    following = client.get(links(first.headers["link"])["next"])
    assert "status=succeeded" in links(first.headers["link"])["next"] and following.json()["offset"] == 2
    assert set(links(following.headers["link"])) == ({"next", "prev"} if total > 4 else {"prev"})
    assert client.get(links(following.headers["link"])["prev"]).json() == first.json()
    everything = client.get("/designs", params={"limit": 100})
    assert "link" not in everything.headers

    studies = client.get("/studies", params={"limit": 1})
    if studies.json()["total"] > 1:
        assert links(studies.headers["link"])["next"].startswith("/studies?")

    for field, value in (
        ("created_after", "yesterday"),
        ("created_before", "2024-13-01"),
        ("study_id", "0"),
        ("idempotency_key", ""),
    ):
        bad = client.get("/designs", params={field: value})
        assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == f"query.{field}", bad.text


def test_the_design_links_to_its_gains_history_plots_and_events(server: Server) -> None:
    design = server.client.post("/designs", json=quick()).json()
    wait_status(server.client, design["id"], "succeeded")
    base = f"/designs/{design['id']}"
    assert design["links"]["gains_npz"] == f"{base}/gains?format=npz"
    assert design["links"]["gains_mat"] == f"{base}/gains?format=mat"
    assert design["links"]["events"] == f"{base}/events"
    for name in ("self", "problem", "result", "gains", "gains_npz", "gains_mat", "history", "events"):
        assert server.client.get(design["links"][name]).status_code == 200, name
    for name in ("convergence_plot", "errors_plot"):
        picture = server.client.get(design["links"][name])
        assert picture.status_code == 200 and picture.headers["content-type"] == "image/png", name


def test_the_openapi_document_links_each_submission_to_every_operation_on_its_id(server: Server) -> None:
    spec = server.client.get("/openapi.json").json()
    operations = {
        (path, operation["operationId"])
        for path, methods in spec["paths"].items()
        for operation in methods.values()
        if isinstance(operation, dict) and "operationId" in operation
    }
    existing = {operation_id for _, operation_id in operations}
    for origin, parameter in (("/designs", "design_id"), ("/studies", "study_id")):
        accepted = spec["paths"][origin]["post"]["responses"]["202"]
        assert "Retry-After" in accepted["headers"]
        linked = accepted["links"]
        assert {link["operationId"] for link in linked.values()} <= existing
        assert all(link["parameters"] == {parameter: "$response.body#/id"} for link in linked.values())
        taking_the_id = {operation_id for path, operation_id in operations if f"{{{parameter}}}" in path}
        assert taking_the_id and {link["operationId"] for link in linked.values()} == taking_the_id
    events = spec["paths"]["/designs/{design_id}/events"]["get"]["responses"]["200"]["content"]
    assert list(events) == ["text/event-stream"]
    assert "304" in spec["paths"]["/designs/{design_id}"]["get"]["responses"]
