"""Studies over HTTP: candidates are ordinary queued designs, survive a restart, and are ranked as locally."""

from __future__ import annotations

from service_support import PATIENCE, wait_for
from test_service_api import assert_problem

from dse_engine import paper_document
from dse_engine import study as local_study
from dse_engine.model.document import parse_problem

NOISE = {"process": 0.01, "measurement": 0.1}


def finished_study(client, study_id: int) -> dict:
    def done() -> dict | None:
        study = client.get(f"/studies/{study_id}").json()
        return study if study["status"] in ("succeeded", "failed", "cancelled") else None

    return wait_for(done, f"study {study_id} to finish", timeout=PATIENCE * 4)


def test_a_study_survives_a_restart_loses_no_candidate_and_runs_none_twice(start_server) -> None:
    server = start_server(workers=1)
    problem = {**paper_document("gb"), "options": {"noise": NOISE}}
    body = {"problem": problem, "changes": ["remove_edge"]}
    submitted = server.client.post("/studies", json=body, headers={"Idempotency-Key": "gb-removals"})
    assert submitted.status_code == 202 and submitted.headers["location"] == f"/studies/{submitted.json()['id']}"
    study_id = submitted.json()["id"]
    assert submitted.json()["progress"] == {"done": 0, "total": 6} and submitted.json()["status"] == "queued"
    wait_for(lambda: server.client.get(f"/studies/{study_id}").json()["progress"]["done"] >= 2, "two candidates")
    before = {r["design_id"]: r for r in server.client.get(f"/studies/{study_id}").json()["results"]}
    first = {i: server.client.get(f"/designs/{i}").json() for i in before}
    server.stop()  # a graceful restart in the middle of the study

    server = start_server(workers=2)
    again = server.client.post("/studies", json=body, headers={"Idempotency-Key": "gb-removals"})
    assert again.json()["id"] == study_id and again.headers["idempotent-replayed"] == "true"
    study = finished_study(server.client, study_id)
    assert study["status"] == "succeeded" and study["progress"] == {"done": 6, "total": 6}
    ids = [result["design_id"] for result in study["results"]]
    assert len(set(ids)) == 6
    for design_id in ids:
        design = server.client.get(f"/designs/{design_id}").json()
        assert design["status"] == "succeeded"
        if design_id in first:  # finished before the restart: not run again
            assert design["attempt"] == 1 and design["finished_at"] == first[design_id]["finished_at"]
        else:
            assert design["attempt"] <= 2
    # The paper's story: with every eigenvalue of A outside the unit circle, only 2→4 may go.
    assert study["best"]["change"] == {"kind": "remove_edge", "source": "2", "target": "4"}
    assert "Not essential: edge 2→4" in study["summary"]
    # The document a local study writes, floors and ranking included (the not-detectable candidates too).
    local = local_study(parse_problem(problem), ["remove_edge"], keep_results=False).model_dump(mode="json")
    served = {key: study[key] for key in local}
    served["results"] = [{k: v for k, v in r.items() if k != "design_id"} for r in study["results"]]
    served["best"] = {k: v for k, v in study["best"].items() if k != "design_id"}
    assert served == local
    assert server.client.get(f"/studies/{study_id}/plots/ranking.svg").status_code == 200
    listing = server.client.get("/studies").json()
    assert [item["id"] for item in listing["items"]] == [study_id]


def test_a_cancelled_study_stops_what_has_not_run(make_client) -> None:
    client = make_client()
    body = {"problem": paper_document("gb"), "changes": ["remove_edge", "add_sensor"]}
    study = client.post("/studies", json=body).json()
    cancelled = client.post(f"/studies/{study['id']}/cancel").json()
    assert cancelled["progress"]["total"] == study["progress"]["total"]
    ended = finished_study(client, study["id"])
    assert ended["status"] == "cancelled"
    assert any(result["outcome"] == "cancelled" for result in ended["results"])


def test_bad_studies_name_the_field(make_client) -> None:
    client = make_client(max_study_candidates=3)
    problem = paper_document("gb")
    many = assert_problem(client.post("/studies", json={"problem": problem, "changes": ["add_edge"]}), 422)
    assert many["errors"][0]["field"] == "changes" and "more than 3" in many["errors"][0]["message"]
    wrong = {"problem": problem, "changes": ["add_wing", {"kind": "add_edge", "source": "1", "target": "9"}]}
    fields = {error["field"] for error in assert_problem(client.post("/studies", json=wrong), 422)["errors"]}
    assert fields == {"changes[0]", "changes[1].target"}
    objective = assert_problem(
        client.post("/studies", json={"problem": problem, "changes": ["remove_edge"], "objective": "cheapest"}), 422
    )
    assert objective["errors"][0]["field"] == "objective"
    assert_problem(client.get("/studies/99"), 404)


def test_study_errors_are_titled_by_what_is_wrong_the_request_or_its_problem(make_client) -> None:
    client = make_client()
    problem = paper_document("gb")
    wrong = {"problem": problem, "changes": ["add_wing", {"kind": "add_edge", "source": "1", "target": "9"}]}
    refused = assert_problem(client.post("/studies", json=wrong), 422)
    assert refused["title"] == "Invalid study request" and "study request" in refused["detail"]
    assert {error["field"] for error in refused["errors"]} == {"changes[0]", "changes[1].target"}
    broken = {**problem, "edges": [*problem["edges"], {"source": "1", "target": "9"}]}
    unsound = assert_problem(client.post("/studies", json={"problem": broken, "changes": ["remove_edge"]}), 422)
    assert unsound["title"] == "Invalid problem document"
    assert [error["field"] for error in unsound["errors"]] == ["problem.edges[6].target"]  # a path into the body
    noiseless = {"problem": problem, "changes": ["remove_edge"], "objective": "min_variance"}
    needs_noise = assert_problem(client.post("/studies", json=noiseless), 422)
    assert needs_noise["title"] == "Invalid problem document"
    assert needs_noise["errors"][0]["field"] == "problem.options.noise"


def test_kinds_may_be_spelled_with_hyphens_and_are_stored_with_underscores(make_client) -> None:
    client = make_client()
    problem = paper_document("gb")
    explicit = {"kind": "remove-edge", "source": "2", "target": "4"}
    hyphens = {"problem": problem, "changes": ["remove-sensor", explicit]}
    study = client.post("/studies", json=hyphens, headers={"Idempotency-Key": "spelled"})
    assert study.status_code == 202, study.json()
    underscores = {"problem": problem, "changes": ["remove_sensor", {**explicit, "kind": "remove_edge"}]}
    again = client.post("/studies", json=underscores, headers={"Idempotency-Key": "spelled"})
    assert again.json()["id"] == study.json()["id"] and again.headers["idempotent-replayed"] == "true"
    client.post(f"/studies/{study.json()['id']}/cancel")
    schema = client.get("/openapi.json").json()["components"]["schemas"]
    assert (
        '"add_edge", "add_sensor", "remove_edge", "remove_sensor"'
        in schema["StudyRequest"]["properties"]["changes"]["description"]
    )
    kinds = ["add_edge", "remove_edge", "punctual_edge", "reliable_edge"]
    assert schema["EdgeChange"]["properties"]["kind"]["enum"] == kinds
    floors = schema["Floors"]["properties"]
    assert "summed over nodes" in floors["information_floor"]["description"]
    assert {"rate_floor", "loss_floor", "note"} <= set(floors)
