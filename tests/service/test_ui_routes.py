"""The dashboard's routes in-process (TestClient, a SQLite file, a real worker; the list also on PostgreSQL): whose
designs a page shows, the sign-in cookie, the refusal of forms posted from elsewhere, the simulation form, the
comparison, the filters and the paging of the designs list."""

from __future__ import annotations

import html
import re
from datetime import UTC, datetime

import pytest
from service_problems import ENDLESS, quick
from service_support import wait_status

from dse_engine import DesignLimits, ProblemDocument
from service.db.database import Database
from service.store.base import Caller
from service.store.repository import DesignStore

SAME_ORIGIN = {"Origin": "http://testserver"}


def _ids(html: str) -> list[int]:
    """The designs a list page shows, by the ids of its rows."""
    return [int(found) for found in re.findall(r'<tr id="design-(\d+)"', html)]


def test_a_key_sees_its_own_designs_and_nothing_without_signing_in(make_client) -> None:
    client = make_client(api_keys="key-a,key-b")
    mine = client.post("/designs", json=quick(), headers={"Authorization": "Bearer key-a"}).json()["id"]
    theirs = client.post("/designs", json=quick(1.5), headers={"Authorization": "Bearer key-b"}).json()["id"]

    for path in ("/ui/designs", f"/ui/designs/{mine}", f"/ui/designs/{mine}/events", "/ui/submit", "/ui/studies"):
        answer = client.get(path)
        assert answer.status_code == 401 and 'name="key"' in answer.text and _ids(answer.text) == [], path
    wrong = client.post("/ui/sign-in", data={"key": "key-c"}, headers=SAME_ORIGIN)
    assert wrong.status_code == 401 and "set-cookie" not in wrong.headers
    assert "not one of this service's keys" in html.unescape(wrong.text)

    form = {"key": "key-a", "next": "//elsewhere.example/"}
    signed = client.post("/ui/sign-in", data=form, headers=SAME_ORIGIN, follow_redirects=False)
    assert signed.status_code == 303 and signed.headers["location"] == "/ui/designs", "never sent to another site"
    cookie = signed.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie and "path=/ui" in cookie
    assert _ids(client.get("/ui/designs").text) == [mine]
    assert client.get(f"/ui/designs/{theirs}").status_code == 404
    for path in ("events", "row", "comparison", "download/problem.json", "plots/errors.png"):
        assert client.get(f"/ui/designs/{theirs}/{path}").status_code == 404, path
    assert client.post(f"/ui/designs/{theirs}/cancel", headers=SAME_ORIGIN).status_code == 404
    # the API itself does not take the dashboard's cookie: it still wants the bearer key
    assert client.get(f"/designs/{mine}").status_code == 401


def test_a_form_posted_from_another_site_changes_nothing(make_client) -> None:
    client = make_client()
    design = client.post("/designs", json=ENDLESS).json()["id"]  # queued or running: cancellable either way
    for headers in ({}, {"Origin": "https://elsewhere.example"}, {"Referer": "https://elsewhere.example/ui/designs"}):
        assert client.post(f"/ui/designs/{design}/cancel", headers=headers).status_code == 403
        assert client.post("/ui/submit", data={"pasted": "{}"}, headers=headers).status_code == 403
    untouched = client.get(f"/designs/{design}").json()
    assert untouched["cancel_requested"] is False and untouched["status"] in ("queued", "running")
    answer = client.post(f"/ui/designs/{design}/cancel", headers=SAME_ORIGIN, follow_redirects=False)
    assert answer.status_code == 303
    wait_status(client, design, "cancelled")


def test_the_simulation_form_draws_the_apis_simulation_or_names_the_field(make_client) -> None:
    client = make_client()
    design = client.post("/designs", json=quick()).json()["id"]
    wait_status(client, design, "succeeded")
    drawn = client.post(f"/ui/designs/{design}/simulations", data={"steps": "20", "seed": "3"}, headers=SAME_ORIGIN)
    simulated = client.post(f"/designs/{design}/simulations", json={"steps": 20, "seed": 3}).json()["error_norms"]
    lines = re.findall(r'<polyline fill="none" stroke="[^"]+" stroke-width="2" points="([^"]+)"', drawn.text)
    assert 'data-points="21"' in drawn.text and len(lines) == len(simulated) == 2
    noisy = {"steps": "20", "runs": "4", "noise": '{"process": 0.01, "measurement": 0.1}'}
    monte_carlo = client.post(f"/ui/designs/{design}/simulations", data=noisy, headers=SAME_ORIGIN).text
    assert "RMSE over runs" in monte_carlo and 'data-points="21"' in monte_carlo
    for wrong, field in (({"steps": "-1"}, "steps"), ({"steps": "5", "noise": "{process"}, "noise is not JSON")):
        refused = client.post(f"/ui/designs/{design}/simulations", data=wrong, headers=SAME_ORIGIN).text
        assert 'role="alert"' in refused and field in refused and "<svg" not in refused


@pytest.mark.both_databases  # the objective filter reads the stored document's JSON, which each database does its way
def test_the_designs_list_filters_and_pages(make_client, database: Database) -> None:
    store = DesignStore(database, Caller.of_host("testclient"))
    fastest = ProblemDocument.model_validate({**quick(), "options": {"objective": "fastest"}})
    plain = ProblemDocument.model_validate(quick())
    now = datetime.now(UTC)
    limits = DesignLimits()
    ids = [store.submit(fastest if k % 10 == 0 else plain, None, now, limits=limits).design.id for k in range(53)]
    for design_id in ids:  # ended before any worker looks: the list is what is tested, not the runs
        assert store.request_cancel(design_id, datetime.now(UTC)).status.value == "cancelled"
    client = make_client()

    first = client.get("/ui/designs")
    assert _ids(first.text) == ids[::-1][:50] and "Designs 1–50 of 53" in first.text
    older = re.search(r'href="([^"]*page_number=2[^"]*)">Older', first.text)
    second = client.get(older[1].replace("&amp;", "&"))
    assert _ids(second.text) == ids[::-1][50:] and "Newer" in second.text and "Older" not in second.text

    chosen = client.get("/ui/designs", params={"objective": "fastest", "status": "cancelled"})
    assert _ids(chosen.text) == [i for k, i in enumerate(ids) if k % 10 == 0][::-1]
    assert _ids(client.get("/ui/designs", params={"status": "succeeded"}).text) == []
    # The same plant, sensors and graph: beside each other, only what differs.
    compared = client.get(f"/ui/designs/{ids[0]}/comparison").text
    assert re.findall(r'<th scope="row">([^<]+)</th>', compared) == ["options.objective"]
    unknown = html.unescape(client.get("/ui/designs", params={"status": "finished", "study": "x"}).text)
    assert "Status 'finished' is not one of" in unknown and "Study 'x' is not a study id" in unknown
