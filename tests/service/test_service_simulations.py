"""Monte Carlo simulations and comparisons with the Kalman baselines, over HTTP on a real app and worker."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from service_support import wait_status
from test_service_api import assert_problem

from dse_engine import paper_document
from dse_engine.io.plots import COMPARISON_BAND

NOISE = {"process": 0.01, "measurement": 0.1}


@pytest.fixture(scope="module")
def gb(tmp_path_factory: pytest.TempPathFactory):
    """The paper's G_b designed with its own noise model, and the app that designed it."""
    from service_support import FAST

    from service.app import create_app
    from service.config import Settings

    path = tmp_path_factory.mktemp("simulations") / "dse.db"
    settings = Settings(database_url=f"sqlite:///{path}", workers=1, max_simulation_runs=50, **FAST)
    with TestClient(create_app(settings)) as client:
        document = paper_document("gb")
        document["options"] = {"noise": NOISE}
        design_id = client.post("/designs", json=document).json()["id"]
        assert wait_status(client, design_id, "succeeded")["outcome"] == "feasible"
        yield client, design_id


def test_a_noisy_lossy_simulation_reports_the_monte_carlo_statistics(gb) -> None:
    client, design_id = gb
    body = {"steps": 60, "runs": 10, "seed": 4, "link_loss": 0.01}
    answer = client.post(f"/designs/{design_id}/simulations", json=body)
    assert answer.status_code == 200, answer.text
    data = answer.json()
    for key in ("rmse", "rmse_p05", "rmse_p95"):
        assert set(data[key]) == {"1", "2", "3", "4", "5"} and len(data[key]["4"]) == 61
    assert set(data["exact_steady_state_mse"]) == set(data["steady_state_mse"]) == {"1", "2", "3", "4", "5"}
    assert 0 <= data["realised_loss_rate"] < 0.05
    assert client.post(f"/designs/{design_id}/simulations", json=body).json() == data  # same seed, same numbers
    # G_b is not mean-square stable at 1 % loss: no exact lossy value, and the answer says why its mean means little.
    assert set(data["steady_state_stderr"]) == {"1", "2", "3", "4", "5"}
    assert set(data["exact_lossy_steady_state_mse"].values()) == {None}
    assert data["trust_note"].startswith("Not mean-square stable")


def test_a_lossy_simulation_gives_the_exact_lossy_mse_and_says_when_its_mean_cannot_be_trusted(gb) -> None:
    client, design_id = gb
    body = {"steps": 60, "runs": 10, "seed": 4, "link_loss": 0.001}
    data = client.post(f"/designs/{design_id}/simulations", json=body).json()
    exact, lossless = data["exact_lossy_steady_state_mse"], data["exact_steady_state_mse"]
    assert all(exact[node] > lossless[node] for node in exact)  # mean-square stable at 0.1 %, and loss costs
    assert "E‖e‖⁴ is unbounded" in data["trust_note"]  # node 1 hears one neighbour and cannot see λ = 10


def test_without_noise_or_loss_a_simulation_is_the_exact_noise_free_one(gb) -> None:
    client, design_id = gb
    noisy = client.post(f"/designs/{design_id}/simulations", json={"steps": 5}).json()
    assert "rmse" in noisy  # the design's own options.noise is the default
    free = client.post(f"/designs/{design_id}/simulations", json={"steps": 5, "noise": {"process": 0}}).json()
    assert "rmse" in free and free["exact_steady_state_mse"]["1"] == 0.0


def test_bad_simulation_requests_name_each_field(gb) -> None:
    client, design_id = gb
    body = {"steps": 10, "runs": 51, "link_loss": {"1->3": 1.0}, "noise": {"process": [[1, 2], [0, 1]]}}
    fields = {
        error["field"]
        for error in assert_problem(client.post(f"/designs/{design_id}/simulations", json=body), 422)["errors"]
    }
    assert fields == {"runs", "link_loss['1->3']", "noise.process"}
    negative = {"steps": 10, "noise": {"process": -1.0, "measurement": {"9": 0.1}}}
    fields = {
        error["field"]
        for error in assert_problem(client.post(f"/designs/{design_id}/simulations", json=negative), 422)["errors"]
    }
    assert fields == {"noise.process", "noise.measurement.9"}


def test_a_comparison_puts_the_design_beside_the_centralised_floor(gb) -> None:
    client, design_id = gb
    answer = client.post(f"/designs/{design_id}/comparisons", json={"steps": 200, "runs": 10, "seed": 1})
    assert answer.status_code == 200, answer.text
    data = answer.json()
    summary = {row["estimator"]: row for row in data["summary"]}
    assert summary["centralized_kalman"]["ratio_to_centralized"] == 1.0
    # The paper's plant has an eigenvalue of 10: every hop multiplies the error, far above the floor.
    assert summary["design"]["ratio_to_centralized"] > 10
    assert data["estimators"]["local_kalman"]["status"] == "not_applicable"
    again = client.post(
        f"/designs/{design_id}/comparisons",
        json={"steps": 50, "runs": 5, "estimators": ["design", f"design:{design_id}", "oracle", "design:999"]},
    )
    fields = {error["field"] for error in assert_problem(again, 422)["errors"]}
    assert fields == {"estimators[2]", "estimators[3]"}


def test_the_comparison_plot_is_a_picture(gb) -> None:
    client, design_id = gb
    png = client.get(f"/designs/{design_id}/plots/comparison.png", params={"steps": 50, "runs": 5})
    assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    svg = client.get(f"/designs/{design_id}/plots/comparison.svg", params={"steps": 50, "runs": 5, "width": 300})
    assert svg.status_code == 200 and b'width="300px"' in svg.content
    # the service's own title, and what the shaded band is, as on the command line's plot
    assert f"<!-- Design {design_id} against the Kalman baselines ({COMPARISON_BAND}) -->".encode() in svg.content
