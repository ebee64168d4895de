"""Baselines on the same draws: the centralised floor, local filters, the Kalman consensus filter, the summary."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from dse_engine import DesignOptions, Gains, Problem, ProblemError, design
from dse_engine.baselines.comparison import ComparisonOptions, compare
from dse_engine.baselines.kcf import default_consensus_gain
from dse_engine.checks.kalman import steady_state_predictor
from dse_engine.io.plots import comparison_plot
from dse_engine.simulation.stochastic import prepare

Z = 4.0  # two-sided P(|N(0,1)| > 4) ≈ 6e-5
A = np.array([[1.05, 0.2, 0.0], [0.0, 0.95, 0.3], [0.0, 0.0, 0.9]])
IDS = ["1", "2", "3"]
C = [[[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]]]
NOISE = {"process": 0.05, "measurement": {"1": 0.2, "2": 0.3, "3": 0.1}}


def network(edges) -> Problem:
    return Problem.build(A, C, edges, node_ids=IDS, options=DesignOptions(noise=NOISE, objective="min_variance"))


COMPLETE = [(a, b) for a in IDS for b in IDS if a != b]
RING = [("1", "2"), ("2", "3"), ("3", "1")]


@pytest.fixture(scope="module")
def complete():
    """Every sensor, a complete graph, and the minimum-variance design on it."""
    problem = network(COMPLETE)
    return problem, design(problem).gains


def late(series: dict, start: int) -> np.ndarray:
    return np.array([values[start:] for values in series.values()], dtype=float)


def test_nothing_beats_the_centralised_kalman_filter_with_every_sensor_on_a_complete_graph(complete):
    problem, gains = complete
    result = compare(problem, {"design": gains}, ComparisonOptions(runs=200, steps=1000, seed=3))
    floor = steady_state_predictor(A, np.vstack(C), 0.05 * np.eye(3), np.diag([0.2, 0.3, 0.1])).mse
    central = result.estimators["centralized_kalman"]
    assert central.status == "ok"
    for node_id in IDS:
        assert abs(central.steady_state_mse[node_id] - floor) <= Z * central.steady_state_stderr[node_id]
    ok = [name for name, estimator in result.estimators.items() if estimator.status == "ok"]
    assert set(ok) == {"design", "centralized_kalman", "local_kalman", "kalman_consensus"}
    for name in ok:
        estimator = result.estimators[name]
        for node_id, mse in estimator.steady_state_mse.items():
            assert mse >= floor - Z * estimator.steady_state_stderr[node_id], (name, node_id)
    ratios = {row.estimator: row.ratio_to_centralized for row in result.summary}
    assert ratios["centralized_kalman"] == 1.0
    assert ratios["design"] > 1.0 and ratios["local_kalman"] > 1.0


def test_the_designs_monte_carlo_agrees_with_its_exact_mse(complete):
    problem, gains = complete
    estimator = compare(problem, {"design": gains}, ComparisonOptions(runs=200, steps=1000, estimators=["design"]))
    estimator = estimator.estimators["design"]
    for node_id in IDS:
        error = estimator.steady_state_mse[node_id] - estimator.exact_steady_state_mse[node_id]
        assert abs(error) <= Z * estimator.steady_state_stderr[node_id]


def test_the_consensus_filter_on_a_complete_graph_is_the_centralised_filter():
    # Every node fuses every measurement and all start at 0: the consensus term is zero and each
    # node runs the time-varying centralised Kalman filter, which converges to the steady-state one
    # fed with the same draws.
    problem = network(COMPLETE)
    options = ComparisonOptions(runs=5, steps=300, estimators=["centralized_kalman", "kalman_consensus"])
    result = compare(problem, {}, options)
    central, consensus = result.estimators["centralized_kalman"], result.estimators["kalman_consensus"]
    assert_allclose(late(consensus.rmse, 100), late(central.rmse, 100), rtol=1e-8)
    assert not np.allclose(late(consensus.rmse, 0)[:, :3], late(central.rmse, 0)[:, :3], rtol=1e-8)


def literal_consensus(problem: Problem, options: ComparisonOptions, gain: float) -> np.ndarray:
    """Olfati-Saber's Algorithm 1 on simulated x(t) and y_i(t), in information form; ‖x − x̄_i‖, (runs, T+1, N)."""
    setup = prepare(problem, options, options.steps)
    n, N, runs = problem.n_states, problem.n_nodes, setup.runs
    noise = setup.noise
    chunks = list(setup.draws(1).chunks())
    w = np.concatenate([c[2] for c in chunks])
    v = np.concatenate([c[3] for c in chunks])
    lost = np.concatenate([c[4] for c in chunks]) if chunks[0][4] is not None else None
    x0 = np.random.default_rng(setup.seed).standard_normal((runs, n))
    offsets = np.cumsum([0, *(c.shape[0] for c in problem.C)])
    inverse = [np.linalg.inv(sigma) for sigma in noise.measurement]
    norms = np.empty((runs, options.steps + 1, N))
    for r in range(runs):
        x, prior, P = x0[r], np.zeros((N, n)), [np.eye(n) for _ in range(N)]
        norms[r, 0] = np.linalg.norm(x - prior, axis=1)
        for t in range(options.steps):
            z = [problem.C[i] @ x + v[t, r, offsets[i] : offsets[i + 1]] for i in range(N)]
            u = [problem.C[i].T @ inverse[i] @ z[i] for i in range(N)]
            U = [problem.C[i].T @ inverse[i] @ problem.C[i] for i in range(N)]
            following = np.empty_like(prior)
            for i in range(N):
                delivered = [lost is None or not lost[t, r, k] for k in range(len(problem.edges))]
                arrived = [j for k, (j, target) in enumerate(problem.edges) if target == i and delivered[k]]
                y = u[i] + sum((u[j] for j in arrived), np.zeros(n))
                S = U[i] + sum((U[j] for j in arrived), np.zeros((n, n)))
                M = np.linalg.inv(np.linalg.inv(P[i]) + S)
                gamma = gain / (1 + np.linalg.norm(M, "fro"))
                consensus = sum((prior[j] - prior[i] for j in arrived), np.zeros(n))
                estimate = prior[i] + M @ (y - S @ prior[i]) + gamma * M @ consensus
                P[i] = A @ M @ A.T + noise.process
                following[i] = A @ estimate
            x = A @ x + w[t, r]
            prior = following
            norms[r, t + 1] = np.linalg.norm(x - prior, axis=1)
    return norms


@pytest.mark.parametrize("link_loss", [0.0, 0.4])
def test_the_consensus_filter_in_error_coordinates_is_the_literal_algorithm(link_loss):
    problem = network(RING)
    options = ComparisonOptions(runs=2, steps=40, seed=4, link_loss=link_loss, estimators=["kalman_consensus"])
    gain = default_consensus_gain(problem)
    consensus = compare(problem, {}, options).estimators["kalman_consensus"]
    norms = literal_consensus(problem, options, gain)
    assert_allclose(late(consensus.rmse, 0).T, np.sqrt((norms**2).mean(axis=0)), rtol=1e-8)


def test_every_estimator_sees_the_same_draws_and_loss_only_touches_the_networked_ones(complete):
    problem, gains = complete
    names = ["design", "design:copy", "centralized_kalman", "local_kalman"]
    options = ComparisonOptions(runs=4, steps=200, seed=9, estimators=names)
    lossless = compare(problem, {"design": gains, "design:copy": gains}, options)
    lossy = compare(problem, {"design": gains, "design:copy": gains}, options.model_copy(update={"link_loss": 0.5}))
    for result in (lossless, lossy):
        assert result.estimators["design"].rmse == result.estimators["design:copy"].rmse
    for name in ("centralized_kalman", "local_kalman"):
        assert lossless.estimators[name].rmse == lossy.estimators[name].rmse
    assert lossless.estimators["design"].rmse != lossy.estimators["design"].rmse


def test_local_filters_run_only_where_the_node_alone_is_detectable():
    local = compare(network(RING), {}, ComparisonOptions(runs=3, steps=50, estimators=["local_kalman"]))
    local = local.estimators["local_kalman"]
    assert local.status == "ok"
    assert list(local.rmse) == ["1"]  # x1 sees x2 and x3 through A; nodes 2 and 3 miss the mode 1.05
    assert "node '2'" in local.message and "node '3'" in local.message
    stable = Problem.build(np.diag([0.5, 0.2, -0.3]), C, RING, node_ids=IDS, options=DesignOptions(noise=NOISE))
    local = compare(stable, {}, ComparisonOptions(runs=3, steps=50, estimators=["local_kalman"]))
    assert list(local.estimators["local_kalman"].rmse) == IDS


def test_on_the_paper_plant_the_distributed_estimators_are_far_from_the_floor(paper_designs):
    problem, result = paper_designs("gb")
    options = ComparisonOptions(runs=20, steps=500, seed=1, noise={"process": 0.01, "measurement": 0.1})
    comparison = compare(problem, {"design": result.gains}, options)
    estimators = comparison.estimators
    assert estimators["design"].status == "ok"
    assert estimators["centralized_kalman"].status == "ok"
    assert estimators["local_kalman"].status == "not_applicable"  # one state per node, four unstable modes
    assert estimators["kalman_consensus"].status == "diverged"
    assert f"at step {estimators['kalman_consensus'].diverged_at}" in estimators["kalman_consensus"].message
    rows = {row.estimator: row for row in comparison.summary}
    assert rows["design"].ratio_to_centralized > 100
    assert rows["kalman_consensus"].mean_mse is None

    data = json.loads(json.dumps(comparison.model_dump(mode="json")))
    assert set(data) == {"estimators", "summary", "information_floor"}
    assert set(data["estimators"]["design"]) == {"status", "message", "rmse", "steady_state_mse"}
    assert data["estimators"]["kalman_consensus"]["rmse"] is None
    assert list(data["estimators"]["design"]["rmse"]) == list(problem.node_ids)
    assert len(data["estimators"]["design"]["rmse"]["1"]) == 501
    assert set(data["summary"][0]) == {
        "estimator",
        "mean_mse",
        "worst_mse",
        "ratio_to_centralized",
        "ratio_to_information_floor",
    }

    png = comparison_plot(comparison, width=400, height=300)
    assert png.startswith(b"\x89PNG")
    assert b"<svg" in comparison_plot(comparison, format="svg", width=400, height=300)


@pytest.mark.parametrize(
    ("options", "gain_sets", "field"),
    [
        ({"estimators": ["design", "centralized_kalman", "extended_kalman"]}, {"design": None}, "estimators[2]"),
        ({"estimators": ["centralized_kalman", "design:17"]}, {}, "estimators[1]"),
        ({"estimators": ["local_kalman", "local_kalman"]}, {}, "estimators[1]"),
        ({"estimators": ["design"]}, {}, "estimators[0]"),
        ({"estimators": ["kalman_consensus"], "consensus_gain": 0.0}, {}, "consensus_gain"),
        ({"estimators": ["centralized_kalman"], "runs": 0}, {}, "runs"),
        ({"estimators": ["centralized_kalman"], "link_loss": {"1->2": 1.0}}, {}, "link_loss['1->2']"),
        ({"estimators": ["centralized_kalman"], "noise": {"process": [[1, 0], [0, 1]]}}, {}, "noise.process"),
    ],
    ids=["unknown", "stored design without gains", "twice", "design without gains", "gain 0", "runs", "loss", "size"],
)
def test_bad_requests_name_their_field(options, gain_sets, field):
    problem = network(RING)
    gain_sets = {name: Gains(np.eye(3), (), ()) for name in gain_sets}
    with pytest.raises(ProblemError) as raised:
        compare(problem, gain_sets, ComparisonOptions(steps=10, **options))
    assert [error.field for error in raised.value.errors] == [field]


def test_a_comparison_without_noise_is_refused():
    problem = Problem.build(A, C, RING, node_ids=IDS)
    with pytest.raises(ProblemError) as raised:
        compare(problem, {}, ComparisonOptions(steps=10, estimators=["centralized_kalman"]))
    assert [error.field for error in raised.value.errors] == ["noise"]


def test_the_same_request_gives_the_same_numbers():
    problem = network(RING)
    options = ComparisonOptions(runs=3, steps=30, seed=2, link_loss=0.3, estimators=["kalman_consensus"])
    first, again = compare(problem, {}, options), compare(problem, {}, options)
    assert first.model_dump() == again.model_dump()
    other = compare(problem, {}, options.model_copy(update={"seed": 3}))
    assert first.model_dump() != other.model_dump()
    start = late(first.estimators["kalman_consensus"].rmse, 0)[:, 0]
    assert_array_equal(start, start[0])  # every estimate starts at 0: one initial error for all nodes


def test_a_consensus_filter_whose_covariance_has_no_bound_is_reported_as_such():
    # On the ring, node 3 fuses x2 and x3 only: the mode 1.05 along x1 is invisible to it, so its P_3
    # grows like 1.05^(2t) and passes 1e100 after about 2360 steps, long before the errors do.
    problem = network(RING)
    options = ComparisonOptions(runs=2, steps=3000, estimators=["kalman_consensus"])
    consensus = compare(problem, {}, options).estimators["kalman_consensus"]
    assert consensus.status == "diverged"
    assert 2000 < consensus.diverged_at < 2700
    assert "covariance" in consensus.message and "node(s) '3'" in consensus.message
    short = compare(problem, {}, options.model_copy(update={"steps": 1000})).estimators["kalman_consensus"]
    assert short.status == "ok" and "ε = 0.5 (the default" in short.message


def test_one_node_without_edges():
    # Nothing to exchange: every estimator is a one-node filter, the design with L = −0.3 a worse one,
    # and a loss probability has no message to act on.
    problem = Problem.build(
        [[0.5]], [[[1.0]]], [], node_ids=["a"], options=DesignOptions(noise={"process": 1.0, "measurement": 1.0})
    )
    gains = Gains(np.eye(1), (np.array([[-0.3]]),), ())
    result = compare(problem, {"design": gains}, ComparisonOptions(steps=300, runs=20, link_loss=0.5))
    assert all(estimator.status == "ok" for estimator in result.estimators.values())
    central = result.estimators["centralized_kalman"].rmse["a"]
    for name in ("local_kalman", "kalman_consensus"):
        assert_allclose(result.estimators[name].rmse["a"][100:], central[100:], rtol=1e-8)
    assert result.estimators["design"].rmse["a"] != central
