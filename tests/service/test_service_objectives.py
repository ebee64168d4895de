"""Design objectives over HTTP: the fastest certified observer, and the figures every result reports."""

from __future__ import annotations

from service_support import PATIENCE, wait_for

from dse_engine import paper_document


def finished(client, design_id: int) -> dict:
    """The design once it has left the queue (the solver objectives take a few seconds)."""

    def done() -> dict | None:
        design = client.get(f"/designs/{design_id}").json()
        return design if design["status"] not in ("queued", "running") else None

    return wait_for(done, f"design {design_id}", timeout=PATIENCE * 5)


def test_the_fastest_design_of_g_b_is_certified_and_reported(make_client) -> None:
    client = make_client()
    document = paper_document("gb")
    document["options"] = {"objective": "fastest", "noise": {"process": 0.01, "measurement": 0.1}}
    design_id = client.post("/designs", json=document).json()["id"]
    design = finished(client, design_id)
    assert design["outcome"] == "feasible" and design["has_gains"]
    rho, bound = design["performance"]["spectral_radius"], design["certificate"]["rate_bound"]
    assert rho <= bound < 0.1  # the default design has ρ(S) = 0.667
    assert design["verification"]["spectral_radius"] == rho
    assert set(design["performance"]["steady_state_mse"]) == {"1", "2", "3", "4", "5"}
    assert design["performance"]["rate_floor"] == 0.0  # (C, A) is observable
    rows = client.get(f"/designs/{design_id}/history").json()["iterations"]
    assert "rate_descent" in {row["program"] for row in rows}
    # the polish's rounds are uncertified by nature, and their stored rows say so
    polish = [row for row in rows if row["program"] == "polish"]
    assert polish and all(
        row["solver_status"] == "uncertified" and "not certified yet" in row["note"] for row in polish
    )
    result = client.get(f"/designs/{design_id}/result").json()
    assert result["certificate"] == design["certificate"] and result["performance"] == design["performance"]


def test_min_variance_on_the_factor_width_path_reports_a_bound_above_the_exact_mse(make_client) -> None:
    client = make_client()
    document = paper_document("gb")
    noise = {"process": 0.01, "measurement": 0.1}
    document["options"] = {"objective": "min_variance", "lyapunov": "factor_width", "noise": noise}
    response = client.post("/designs", json=document)
    assert response.status_code == 202, response.json()
    design = finished(client, response.json()["id"])
    design_id = design["id"]
    assert design["outcome"] == "feasible" and design["certificate"]["lyapunov"] == "factor_width"
    assert sum(design["performance"]["steady_state_mse"].values()) <= design["certificate"]["mse_bound"]
    rows = client.get(f"/designs/{design_id}/history").json()["iterations"]
    assert [row["program"] for row in rows] == ["factor_width_min_variance"]


def test_a_start_the_design_cannot_use_is_refused_naming_it(make_client) -> None:
    document = paper_document("gb")
    document["options"] = {"objective": "fastest", "start": "lmi"}
    response = make_client().post("/designs", json=document)
    assert response.status_code == 422
    (error,) = response.json()["errors"]
    assert error["field"] == "options.start" and "does not run Algorithm 1" in error["message"]
