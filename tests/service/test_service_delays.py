"""options.link_delay over HTTP: a design for late messages on a real server, its figures re-checked from the
served gains, a simulation with late messages, and bad values refused by name."""

from __future__ import annotations

import pytest
from service_support import finished, wait_status
from test_service_api import assert_problem

from dse_engine import Gains, NoiseSpec, paper_document, parse_problem
from dse_engine.checks.delays import delay_figures
from dse_engine.checks.random_delays import random_delay_figures


def test_a_design_for_messages_three_steps_late_is_served_and_its_figures_recheck(start_server) -> None:
    server = start_server(workers=1)
    document = paper_document("gb")
    document.setdefault("options", {})["link_delay"] = 3
    design = finished(server.client, document)
    assert (design["status"], design["outcome"]) == ("succeeded", "feasible")
    result = server.client.get(f"/designs/{design['id']}/result").json()
    assert result["verification"]["passed"] and "delayed error system" in result["message"]
    problem = parse_problem(document)
    gains = Gains.from_document(server.client.get(f"/designs/{design['id']}/gains").json(), problem)
    figures = delay_figures(problem, gains, [3] * len(problem.edges))
    assert figures.certified_rate is not None and figures.certified_rate < 1
    assert result["performance"]["spectral_radius"] == pytest.approx(figures.spectral_radius, rel=1e-12)
    assert result["performance"]["delayed_states"] == figures.augmented_states
    body = {"steps": 200, "runs": 50, "noise": {"process": 0.01, "measurement": 0.1}, "link_delay": 3}
    simulation = server.client.post(f"/designs/{design['id']}/simulations", json=body)
    assert simulation.status_code == 200
    noise = problem.noise_of(NoiseSpec(process=0.01, measurement=0.1), [])
    exact = delay_figures(problem, gains, [3] * len(problem.edges), noise)
    assert list(simulation.json()["exact_steady_state_mse"].values()) == pytest.approx(exact.node_mse, rel=1e-9)


@pytest.mark.parametrize(
    ("update", "field"),
    [
        ({"link_delay": -1}, "options.link_delay"),
        ({"link_delay": {"1->3": 1}}, "options.link_delay['1->3']"),  # G_b has no edge 1 → 3
        ({"link_delay": 1.5}, "options.link_delay.steps"),  # the form it was read as, as noise's paths say
        ({"link_delay": {"1->2": "2"}}, "options.link_delay.per_edge.1->2.steps"),
        ({"link_delay": 2, "link_loss": 0.001}, "options.link_delay"),
    ],
)
def test_a_bad_link_delay_is_refused_naming_its_field(make_client, update, field) -> None:
    document = paper_document("gb")
    document.setdefault("options", {}).update(update)
    response = make_client().post("/designs", json=document)
    assert [error["field"] for error in assert_problem(response, 422)["errors"]] == [field]


def test_late_messages_without_noise_are_simulated_with_the_delays(make_client) -> None:
    """One noise-free run with link_delay is the delayed error system's, not the on-time simulation."""
    client = make_client()
    document = paper_document("gb")
    design = client.post("/designs", json=document).json()
    wait_status(client, design["id"], "succeeded")
    on_time = client.post(f"/designs/{design['id']}/simulations", json={"steps": 30}).json()
    late = client.post(f"/designs/{design['id']}/simulations", json={"steps": 30, "link_delay": 3}).json()
    # the default design diverges with every message 3 steps late (ρ of the delayed system 1.42)
    assert "diverged" in late["precision_note"] and on_time["precision_note"] is None
    assert late["error_norms"] != on_time.get("error_norms")


def test_a_simulation_with_random_delays_is_served_with_the_exact_figures_of_the_random_delays(make_client) -> None:
    client = make_client()
    document = paper_document("gb")
    design = client.post("/designs", json=document).json()
    wait_status(client, design["id"], "succeeded")
    law = {"model": "random", "probabilities": [0.5, 0.3, 0.2]}
    body = {"steps": 100, "runs": 20, "noise": {"process": 0.01, "measurement": 0.1}, "link_delay": law}
    simulation = client.post(f"/designs/{design['id']}/simulations", json=body)
    assert simulation.status_code == 200
    problem = parse_problem(document)
    gains = Gains.from_document(client.get(f"/designs/{design['id']}/gains").json(), problem)
    noise = problem.noise_of(NoiseSpec(process=0.01, measurement=0.1), [])
    exact = random_delay_figures(problem, gains, [(0.5, 0.3, 0.2)] * len(problem.edges), noise)
    assert exact.stable
    assert list(simulation.json()["exact_steady_state_mse"].values()) == pytest.approx(exact.node_mse, rel=1e-9)
    # fixed delays of 2 steps on every edge cost more than delays of 0, 1 or 2 steps
    fixed = delay_figures(problem, gains, [2] * len(problem.edges), noise)
    assert exact.steady_state_mse < fixed.steady_state_mse


@pytest.mark.parametrize(
    ("link_delay", "field"),
    [
        ({"model": "random", "probabilities": [0.5, 0.4]}, "link_delay.random"),  # sums to 0.9
        (
            {"1->2": {"model": "random", "probabilities": [0.5, -0.5, 1]}},
            "link_delay.per_edge.1->2.random.probabilities[1]",
        ),
        ({"model": "random", "probabilities": [0.0] * 21 + [1.0]}, "link_delay.probabilities"),  # 21 steps
    ],
)
def test_a_bad_random_delay_is_refused_naming_its_field(make_client, link_delay, field) -> None:
    client = make_client()
    design = client.post("/designs", json=paper_document("gb")).json()
    wait_status(client, design["id"], "succeeded")
    response = client.post(f"/designs/{design['id']}/simulations", json={"steps": 10, "link_delay": link_delay})
    assert [error["field"] for error in assert_problem(response, 422)["errors"]] == [field]


def test_a_design_for_random_delays_is_served_and_its_figures_recheck(start_server) -> None:
    """G_b with a tenth of the messages 1, 2 or 3 steps late each: the default design is not mean-square stable,
    the served design is, by the exact analysis of its served gains."""
    server = start_server(workers=1)
    document = paper_document("gb")
    law = [0.7, 0.1, 0.1, 0.1]
    document.setdefault("options", {})["link_delay"] = {"model": "random", "probabilities": law}
    design = finished(server.client, document)
    assert (design["status"], design["outcome"]) == ("succeeded", "feasible")
    result = server.client.get(f"/designs/{design['id']}/result").json()
    assert result["verification"]["passed"] and "random delays" in result["message"]
    problem = parse_problem(document)
    gains = Gains.from_document(server.client.get(f"/designs/{design['id']}/gains").json(), problem)
    figures = random_delay_figures(problem, gains, [tuple(law)] * len(problem.edges))
    assert figures.stable
    performance = result["performance"]
    assert performance["mean_square_spectral_radius"] == pytest.approx(figures.mean_square_radius, rel=1e-9)
    assert set(map(tuple, performance["link_delay_probabilities"].values())) == {tuple(law)}
    undelayed = parse_problem(paper_document("gb"))
    default_id = finished(server.client, paper_document("gb"))["id"]
    default = Gains.from_document(server.client.get(f"/designs/{default_id}/gains").json(), undelayed)
    assert not random_delay_figures(problem, default, [tuple(law)] * len(problem.edges)).stable
