"""options.link_loss over HTTP: a bad value is a 422 naming its field, as the engine names it."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from service_support import Server, finished
from test_service_api import assert_problem

from dse_engine import paper_document, problem_to_document
from dse_engine.checks.evaluation import Evaluation
from dse_engine.model.gains import GainsDocument
from dse_engine.model.options import DesignOptions, NoiseSpec

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from problems import unstable_ring_problem

BURSTY = {"model": "gilbert_elliott", "p_fail": 0.03, "p_recover": 0.3}


@pytest.mark.parametrize(
    ("link_loss", "field"),
    [
        (1.0, "options.link_loss"),
        ({"1->3": 0.1}, "options.link_loss['1->3']"),  # G_b has no edge 1 → 3
        ({"1->2": -0.5}, "options.link_loss['1->2']"),
        ({**BURSTY, "p_recover": 0}, "options.link_loss.p_recover"),
        ({"1->2": {**BURSTY, "mean_burst": 3}}, "options.link_loss['1->2']"),  # both forms
    ],
)
def test_a_bad_link_loss_is_refused_naming_its_key(make_client, link_loss, field) -> None:
    document = paper_document("gb")
    document.setdefault("options", {})["link_loss"] = link_loss
    response = make_client().post("/designs", json=document)
    assert [error["field"] for error in assert_problem(response, 422)["errors"]] == [field]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """`dse serve` with a real worker, shared by this module's tests."""
    directory: Path = tmp_path_factory.mktemp("lossy")
    server = Server(f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1)
    yield server
    server.stop()


def test_a_link_loss_above_the_floor_is_refused_before_it_is_queued(server) -> None:
    """At or above the loss floor no gains are mean-square stable: the server (`dse serve`, real workers) answers
    422 naming options.link_loss and the floor, and queues nothing; below it the design is accepted."""
    document = paper_document("gb")
    document.setdefault("options", {})["link_loss"] = 0.05
    queued = server.client.get("/designs").json()["total"]
    (error,) = assert_problem(server.client.post("/designs", json=document), 422)["errors"]
    assert error["field"] == "options.link_loss"
    assert "loss floor of this plant and graph is 0.01" in error["message"]
    assert server.client.get("/designs").json()["total"] == queued
    document["options"]["link_loss"] = 0.005
    assert server.client.post("/designs", json=document).status_code == 202


def test_a_design_for_bursty_loss_returns_the_exact_markov_figures(server) -> None:
    """`dse serve` with a real worker: a gilbert_elliott options.link_loss is designed (objective feasible) and the
    result's lossy figures are those of the Markov jump system, recomputed here from the returned gains; the
    OpenAPI schema shows the model's fields."""
    noise = NoiseSpec(process=0.01, measurement=0.1)
    problem = unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(noise=noise, link_loss=BURSTY))
    design = finished(server.client, problem_to_document(problem))
    result = server.client.get(design["links"]["result"]).json()
    assert result["outcome"] == "feasible", result["message"]
    performance = result["performance"]
    assert performance["loss_model"] == "gilbert_elliott"
    evaluation = Evaluation(problem, GainsDocument.model_validate(result["gains"]).to_gains(problem))
    assert performance["mean_square_spectral_radius"] == pytest.approx(evaluation.markov().radius().value, abs=1e-9)
    mse, _ = evaluation.lossy_mse()
    assert list(performance["lossy_steady_state_mse"].values()) == pytest.approx(mse.tolist(), abs=1e-9)
    schemas = server.client.get("/openapi.json").json()["components"]["schemas"]
    assert {"p_fail", "p_recover", "mean_loss", "mean_burst"} <= set(schemas["GilbertElliottSpec"]["properties"])


def test_min_variance_under_bursty_loss_is_designed_and_a_rate_is_still_refused(server) -> None:
    """`dse serve` with a real worker: objective min_variance with a gilbert_elliott options.link_loss is accepted
    and descended on the exact Markov MSE (the returned gains' exact MSE, recomputed here, is the result's);
    objective fastest and options.rate stay 422s naming their field."""
    noise = NoiseSpec(process=0.1, measurement=0.1)
    options = DesignOptions(noise=noise, link_loss=BURSTY, objective="min_variance")
    problem = unstable_ring_problem(0, 3, 2, 1.18, options)
    design = finished(server.client, problem_to_document(problem))
    result = server.client.get(design["links"]["result"]).json()
    assert result["outcome"] == "feasible", result["message"]
    assert "then descended to a local optimum of BFGS on the exact bursty MSE" in result["message"]
    mse, _ = Evaluation(problem, GainsDocument.model_validate(result["gains"]).to_gains(problem)).lossy_mse()
    assert list(result["performance"]["lossy_steady_state_mse"].values()) == pytest.approx(mse.tolist(), rel=1e-9)
    for update, field in (({"objective": "fastest"}, "options.objective"), ({"rate": 0.9}, "options.rate")):
        refused = problem.with_options(options.model_copy(update=update))
        (error,) = assert_problem(server.client.post("/designs", json=problem_to_document(refused)), 422)["errors"]
        assert error["field"] == field and "gilbert_elliott" in error["message"]
