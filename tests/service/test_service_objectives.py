"""Design objectives over HTTP: the fastest certified observer, and the figures every result reports."""

from __future__ import annotations

from service_support import PATIENCE, wait_for

from dse_engine import paper_document


def test_the_fastest_design_of_g_b_is_certified_and_reported(make_client) -> None:
    client = make_client()
    document = paper_document("gb")
    document["options"] = {"objective": "fastest", "noise": {"process": 0.01, "measurement": 0.1}}
    design_id = client.post("/designs", json=document).json()["id"]

    def finished() -> dict | None:
        design = client.get(f"/designs/{design_id}").json()
        return design if design["status"] not in ("queued", "running") else None

    design = wait_for(finished, "the fastest design", timeout=PATIENCE * 5)
    assert design["outcome"] == "feasible" and design["has_gains"]
    rho, bound = design["performance"]["spectral_radius"], design["certificate"]["rate_bound"]
    assert rho <= bound < 0.4  # the default design has ρ(S) = 0.667
    assert design["verification"]["spectral_radius"] == rho
    assert set(design["performance"]["steady_state_mse"]) == {"1", "2", "3", "4", "5"}
    assert design["performance"]["rate_floor"] == 0.0  # (C, A) is observable
    programs = {row["program"] for row in client.get(f"/designs/{design_id}/history").json()["iterations"]}
    assert "bisection" in programs
    result = client.get(f"/designs/{design_id}/result").json()
    assert result["certificate"] == design["certificate"] and result["performance"] == design["performance"]
