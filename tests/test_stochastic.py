"""Stochastic simulation: the lossy error recursion, Monte Carlo statistics against exact values, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.linalg import block_diag, solve_discrete_lyapunov

from dse_engine import DesignOptions, Gains, Problem, ProblemError, error_matrix, simulate
from dse_engine.simulation.stochastic import (
    StochasticLimits,
    StochasticOptions,
    initial_errors,
    prepare,
    simulate_stochastic,
)

Z = 4.0  # two-sided P(|N(0,1)| > 4) ≈ 6e-5: a correct estimator fails a test about once in 16 000 runs
NOISE = {"process": 0.02, "measurement": {"1": 0.1, "2": [[0.2, 0.05], [0.05, 0.1]], "3": 0.3}}


def small_network(A: np.ndarray | None = None) -> Problem:
    """Three nodes on a ring plus one chord; node 2 has two outputs."""
    A = np.array([[0.9, 0.3], [-0.2, 0.7]]) if A is None else A
    C = [[[1.0, 0.0]], [[0.0, 1.0], [1.0, 1.0]], [[1.0, -1.0]]]
    return Problem.build(A, C, [("1", "2"), ("2", "3"), ("3", "1"), ("1", "3")], node_ids=["1", "2", "3"])


def random_gains(problem: Problem, seed: int, scale: float = 0.3) -> Gains:
    """Gains with rows of W summing to 1, small enough for ρ(S) < 1 on the stable plant of small_network."""
    rng = np.random.default_rng(seed)
    N, n = problem.n_nodes, problem.n_states
    W = np.zeros((N, N))
    for source, target in problem.edges:
        W[target, source] = rng.uniform(0, 0.4)
    W[np.diag_indices(N)] = 1.0 - W.sum(axis=1)
    gains = Gains(
        W=W,
        L=tuple(-scale * rng.uniform(0, 1) * (problem.A @ np.linalg.pinv(c)) for c in problem.C),
        M=tuple(0.3 * scale * rng.standard_normal((n, n)) for _ in problem.edges),
    )
    assert max(abs(np.linalg.eigvals(error_matrix(problem, gains)))) < 1
    return gains


def literal_runs(problem, gains, steps, options, x0=None, xhat0=None):
    """x(t) and eq. (observer) at every node written out, with the request's own draws.

    A lost message j → i makes node i use x̂_i where x̂_j appears. Returns ‖x − x̂_i‖, (runs, T+1, N).
    """
    setup = prepare(problem, options, steps)
    e0, _ = initial_errors(problem, setup.runs, setup.seed, x0, xhat0)
    n, N, runs = problem.n_states, problem.n_nodes, setup.runs
    ws, vs, losts = [], [], []
    for _, length, w, v, lost in setup.draws(1).chunks():
        ws.append(np.zeros((length, runs, n)) if w is None else w)
        vs.append(np.zeros((length, runs, sum(c.shape[0] for c in problem.C))) if v is None else v)
        losts.append(np.zeros((length, runs, len(problem.edges)), bool) if lost is None else lost)
    w, v, lost = (np.concatenate(a) for a in (ws, vs, losts))
    offsets = np.cumsum([0, *(c.shape[0] for c in problem.C)])
    norms = np.empty((runs, steps + 1, N))
    rng = np.random.default_rng(99)
    for r in range(runs):
        x = rng.standard_normal(n)
        x_hat = x[None, :] - e0[r].reshape(N, n)
        norms[r, 0] = np.linalg.norm(x - x_hat, axis=1)
        for t in range(steps):
            following = np.empty_like(x_hat)
            for i in range(N):
                y = problem.C[i] @ x + v[t, r, offsets[i] : offsets[i + 1]]
                mixed = gains.W[i, i] * x_hat[i]
                correction = gains.L[i] @ (problem.C[i] @ x_hat[i] - y)
                for k, (j, target) in enumerate(problem.edges):
                    if target == i:
                        neighbour = x_hat[i] if lost[t, r, k] else x_hat[j]
                        mixed = mixed + gains.W[i, j] * neighbour
                        correction = correction + gains.M[k] @ (neighbour - x_hat[i])
                following[i] = problem.A @ mixed + correction
            x = problem.A @ x + w[t, r]
            x_hat = following
            norms[r, t + 1] = np.linalg.norm(x - x_hat, axis=1)
    return norms


def as_array(series: dict, ids) -> np.ndarray:
    return np.array([series[node_id] for node_id in ids], dtype=float).T


def test_without_noise_and_loss_every_run_is_the_noise_free_simulation():
    problem = small_network(np.array([[1.2, 0.5], [0.0, -1.1]]))
    gains = random_gains(small_network(), seed=1)  # not convergent on this plant: errors grow
    steps = 25
    free = simulate(problem, gains, steps, seed=7)
    one = simulate_stochastic(problem, gains, steps, StochasticOptions(seed=7, link_loss=0.0))
    assert_allclose(as_array(one.rmse, problem.node_ids), free.error_norms, rtol=1e-12)
    assert_allclose(as_array(one.error_norms, problem.node_ids), free.error_norms, rtol=1e-12)
    x0, xhat0 = [1.0, -2.0], [[0.5, 0.0], [0.0, 1.0], [2.0, 2.0]]
    fixed = simulate(problem, gains, steps, x0=x0, xhat0=xhat0)
    many = simulate_stochastic(problem, gains, steps, StochasticOptions(runs=4, seed=3), x0=x0, xhat0=xhat0)
    for series in (many.rmse, many.rmse_p05, many.rmse_p95):
        assert_allclose(as_array(series, problem.node_ids), fixed.error_norms, rtol=1e-12)
    assert one.realised_loss_rate == 0.0 and many.realised_loss_rate == 0.0


def test_noise_and_lost_messages_follow_the_literal_observer():
    problem = small_network()
    gains = random_gains(problem, seed=2)
    options = StochasticOptions(noise=NOISE, link_loss={"1->2": 0.5, "3->1": 0.3, "1->3": 0.9}, runs=3, seed=5)
    steps = 40
    result = simulate_stochastic(problem, gains, steps, options)
    norms = literal_runs(problem, gains, steps, options)
    assert_allclose(as_array(result.error_norms, problem.node_ids), norms[0], rtol=1e-9)
    assert_allclose(as_array(result.rmse, problem.node_ids), np.sqrt((norms**2).mean(axis=0)), rtol=1e-9)
    assert_allclose(as_array(result.rmse_p95, problem.node_ids), np.percentile(norms, 95, axis=0), rtol=1e-9)
    lossless = simulate_stochastic(problem, gains, steps, options.model_copy(update={"link_loss": 0.0}))
    assert not np.allclose(as_array(lossless.rmse, problem.node_ids), as_array(result.rmse, problem.node_ids))


def test_the_same_request_gives_the_same_numbers_and_another_seed_does_not():
    problem = small_network()
    gains = random_gains(problem, seed=3)
    options = StochasticOptions(noise=NOISE, link_loss=0.2, runs=5, seed=11)
    first = simulate_stochastic(problem, gains, 50, options)
    again = simulate_stochastic(problem, gains, 50, options)
    other = simulate_stochastic(problem, gains, 50, options.model_copy(update={"seed": 12}))
    assert first.model_dump() == again.model_dump()
    assert first.rmse != other.rmse


def window_mean_variance(S: np.ndarray, sigma: np.ndarray, node: int, n: int, window: int) -> float:
    """Var of the mean of q(t) = ‖e_i(t)‖² over ``window`` consecutive stationary steps of one run.

    For a zero-mean Gaussian stationary process, Cov(q(t), q(t+k)) = 2 tr(C_k C_kᵀ) with
    C_k = [S^k Σ]_ii, the node's block of E[e(t+k) e(t)ᵀ].
    """
    block = slice(node * n, (node + 1) * n)
    lagged = sigma.copy()  # S^k Σ
    total = 0.0
    for k in range(window):
        c = lagged[block, block]
        covariance = 2.0 * np.trace(c @ c.T)
        total += (window if k == 0 else 2.0 * (window - k)) * covariance  # pairs (t, s) with |t − s| = k
        if covariance < 1e-16 * total:
            break
        lagged = S @ lagged
    return total / window**2


@pytest.mark.parametrize("case", ["small", "gb"])
def test_monte_carlo_agrees_with_the_exact_steady_state_mse(case, paper_designs):
    if case == "gb":
        problem, design = paper_designs("gb")
        gains, noise = design.numeric_gains(problem), {"process": 0.01, "measurement": 0.1}
    else:
        problem = small_network()
        gains, noise = random_gains(problem, seed=4), NOISE
    runs, steps = 200, 1000
    result = simulate_stochastic(problem, gains, steps, StochasticOptions(noise=noise, runs=runs, seed=21))
    S = error_matrix(problem, gains)
    n, N = problem.n_states, problem.n_nodes
    setup = prepare(problem, StochasticOptions(noise=noise), steps)
    F = np.hstack([np.tile(np.eye(n), (N, 1)), block_diag(*gains.L)])
    Q = F @ block_diag(setup.noise.process, setup.noise.stacked_measurement()) @ F.T
    sigma = solve_discrete_lyapunov(S, Q)
    window = steps + 1 - (steps + 1) // 2
    for i, node_id in enumerate(problem.node_ids):
        exact = np.trace(sigma[i * n : (i + 1) * n, i * n : (i + 1) * n])
        assert result.exact_steady_state_mse[node_id] == pytest.approx(exact, rel=1e-9)
        sd = np.sqrt(window_mean_variance(S, sigma, i, n, window) / runs)
        assert abs(result.steady_state_mse[node_id] - exact) <= Z * sd
        # The reported standard error, from the spread of the runs, estimates the same sd
        # (relative error of a sample sd from 200 runs ≈ 1/√400 = 5%).
        assert 0.75 < result.steady_state_stderr[node_id] / sd < 1.33


def test_realised_loss_rate_matches_the_probabilities():
    problem = small_network()
    gains = random_gains(problem, seed=5)
    runs, steps, E = 40, 500, len(problem.edges)
    for link_loss, expected in ((0.3, 0.3), ({"1->2": 0.6, "2->3": 0.2}, 0.2)):
        result = simulate_stochastic(problem, gains, steps, StochasticOptions(runs=runs, link_loss=link_loss, seed=8))
        sent = runs * steps * E
        assert abs(result.realised_loss_rate - expected) <= Z * np.sqrt(expected * (1 - expected) / sent)


def test_diverging_errors_are_cut_and_named():
    problem = small_network(np.array([[3.0, 0.0], [0.0, 0.5]]))
    gains = random_gains(small_network(), seed=6)
    result = simulate_stochastic(problem, gains, 2000, StochasticOptions(noise=NOISE, runs=3))
    assert result.diverged_at is not None and 0 < result.diverged_at < 2000
    assert f"at step {result.diverged_at}" in result.precision_note
    assert all(value is None for value in result.steady_state_mse.values())
    assert all(value is None for value in result.exact_steady_state_mse.values())
    rmse = result.rmse["1"]
    assert rmse[result.diverged_at] is None and rmse[result.diverged_at - 1] is not None


def test_the_answer_has_the_documented_keys():
    problem = small_network()
    result = simulate_stochastic(problem, random_gains(problem, seed=7), 6, StochasticOptions(noise=NOISE, runs=2))
    data = json.loads(json.dumps(result.model_dump(mode="json")))
    assert set(data) == {
        "steps",
        "error_norms",
        "precision_note",
        "rmse",
        "rmse_p05",
        "rmse_p95",
        "steady_state_mse",
        "exact_steady_state_mse",
        "realised_loss_rate",
        "steady_state_stderr",
        "exact_lossy_steady_state_mse",
        "trust_note",
    }
    for key in ("rmse", "rmse_p05", "rmse_p95", "error_norms"):
        assert list(data[key]) == ["1", "2", "3"] and all(len(v) == 7 for v in data[key].values())
    assert list(data["steady_state_mse"]) == ["1", "2", "3"]


def test_memory_of_a_long_run_does_not_hold_the_runs():
    # The chunks are bounded, so the work arrays do not grow with T; the answer is O(T·N).
    from dse_engine.simulation.draws import CHUNK_FLOATS

    problem = small_network()
    options = StochasticOptions(noise=NOISE, runs=50, seed=1)
    long = StochasticLimits(max_steps=50_000)  # above the default limit, as DSE_MAX_SIMULATION_STEPS may set
    draws = prepare(problem, options, 50_000, limits=long).draws(problem.n_nodes * problem.n_states)
    assert draws.chunk_steps * options.runs * problem.n_nodes * problem.n_states <= CHUNK_FLOATS
    assert draws.chunk_steps < 50_000


@pytest.mark.parametrize(
    ("options", "steps", "limits", "field"),
    [
        ({"noise": {"process": -1.0}}, 10, None, "noise.process"),
        ({"noise": {"process": [[1.0, 0.5], [0.0, 1.0]]}}, 10, None, "noise.process"),
        ({"noise": {"measurement": {"9": 0.1}}}, 10, None, "noise.measurement.9"),
        ({"noise": {"measurement": {"2": [[1.0, 2.0], [2.0, 1.0]]}}}, 10, None, "noise.measurement.2"),
        ({"link_loss": 1.0}, 10, None, "link_loss"),
        ({"link_loss": -0.1}, 10, None, "link_loss"),
        ({"link_loss": {"1->2": 1.5}}, 10, None, "link_loss['1->2']"),
        ({"link_loss": {"2->1": 0.1}}, 10, None, "link_loss['2->1']"),
        ({"runs": 0}, 10, None, "runs"),
        ({"runs": 11}, 10, StochasticLimits(max_runs=10), "runs"),
        ({"runs": 10}, 100, StochasticLimits(max_work=5_000), "runs"),
        ({}, 101, StochasticLimits(max_steps=100), "steps"),
        ({}, -1, None, "steps"),
        ({"seed": -3}, 10, None, "seed"),
    ],
    ids=[
        "negative variance",
        "non-symmetric",
        "unknown node",
        "indefinite",
        "p = 1",
        "p < 0",
        "edge p > 1",
        "not an edge",
        "no runs",
        "too many runs",
        "too much work",
        "too many steps",
        "negative steps",
        "negative seed",
    ],
)
def test_bad_input_names_its_field(options, steps, limits, field):
    problem = small_network()
    with pytest.raises(ProblemError) as raised:
        simulate_stochastic(problem, random_gains(problem, seed=8), steps, StochasticOptions(**options), limits=limits)
    assert [error.field for error in raised.value.errors] == [field]


def test_default_noise_is_the_designs_own():
    problem = small_network()
    with_noise = Problem.build(
        problem.A,
        problem.C,
        [("1", "2"), ("2", "3"), ("3", "1"), ("1", "3")],
        node_ids=["1", "2", "3"],
        options=DesignOptions(noise=NOISE),
    )
    gains = random_gains(problem, seed=9)
    default = simulate_stochastic(with_noise, gains, 30, StochasticOptions(runs=2))
    explicit = simulate_stochastic(problem, gains, 30, StochasticOptions(runs=2, noise=NOISE))
    silent = simulate_stochastic(problem, gains, 30, StochasticOptions(runs=2))
    assert_array_equal(as_array(default.rmse, problem.node_ids), as_array(explicit.rmse, problem.node_ids))
    assert not np.allclose(as_array(default.rmse, problem.node_ids), as_array(silent.rmse, problem.node_ids))


def test_trajectories_of_run_zero_follow_its_errors_and_are_cut_on_the_paper_plant(paper_designs):
    from dse_engine.simulation.noisy_trajectories import stochastic_trajectories

    problem = small_network()
    gains = random_gains(problem, seed=10)
    options = StochasticOptions(noise=NOISE, link_loss=0.3, runs=4, seed=6)
    result = simulate_stochastic(problem, gains, 60, options)
    trajectories = stochastic_trajectories(problem, gains, 60, options, inputs=[])
    assert trajectories.steps == 60 and trajectories.precision_note is None
    from_states = np.linalg.norm(trajectories.x[:, None, :] - trajectories.x_hat, axis=2)
    assert_allclose(from_states, as_array(result.error_norms, problem.node_ids), rtol=1e-9)
    assert set(trajectories.to_dict()) == {"steps", "x", "x_hat"}

    problem, design = paper_designs("gb")
    options = StochasticOptions(noise={"process": 0.01, "measurement": 0.1}, runs=2, seed=1)
    cut = stochastic_trajectories(problem, design.numeric_gains(problem), 100, options)
    assert cut.precision_note is not None and 0 < cut.steps < 100
    exact = simulate_stochastic(problem, design.numeric_gains(problem), 100, options)
    trusted = np.linalg.norm(cut.x[:, None, :] - cut.x_hat, axis=2)
    assert_allclose(trusted, as_array(exact.error_norms, problem.node_ids)[: cut.steps + 1], rtol=1e-5)


@pytest.mark.parametrize(("arguments", "field"), [({"x0": [1.0]}, "x0"), ({"inputs": [1.0]}, "input")])
def test_bad_initial_states_and_inputs_name_their_field(arguments, field):
    problem = small_network()  # B has no columns: any input is the wrong width
    with pytest.raises(ProblemError) as raised:
        simulate_stochastic(problem, random_gains(problem, seed=11), 5, StochasticOptions(), **arguments)
    assert [error.field for error in raised.value.errors] == [field]


def test_monte_carlo_with_lost_messages_agrees_with_the_exact_second_moment():
    from dse_engine.checks.evaluation import Evaluation

    # An unstable plant and neighbours that matter: losing messages changes the MSE by up to 30 %.
    problem = small_network(np.array([[1.2, 0.3], [-0.2, 0.8]]))
    rng = np.random.default_rng(15)
    W = np.zeros((3, 3))
    for source, target in problem.edges:
        W[target, source] = rng.uniform(0, 0.6)
    W[np.diag_indices(3)] = 1 - W.sum(axis=1)
    L = tuple(-0.5 * rng.uniform(0, 1) * (problem.A @ np.linalg.pinv(c)) for c in problem.C)
    gains = Gains(W, L, tuple(0.3 * rng.standard_normal((2, 2)) for _ in problem.edges))
    link_loss = {"1->2": 0.5, "2->3": 0.2, "3->1": 0.7, "1->3": 0.4}
    options = StochasticOptions(noise=NOISE, link_loss=link_loss, runs=200, seed=13)
    result = simulate_stochastic(problem, gains, 1000, options)
    setup = prepare(problem, options, 1000)
    evaluation = Evaluation(problem, gains)
    assert evaluation.mean_square(setup.loss).value < 1
    exact, _ = evaluation.lossy_mse(setup.loss, setup.noise)
    lossless, _ = evaluation.lossy_mse(np.zeros(4), setup.noise)
    stderr = np.array(list(result.steady_state_stderr.values()))
    assert np.max(np.abs(exact - lossless) / stderr) > 20  # the loss shows, far beyond Monte Carlo error
    for i, node_id in enumerate(problem.node_ids):
        assert lossless[i] == pytest.approx(result.exact_steady_state_mse[node_id], rel=1e-9)
        # the per-run means are independent, so their spread gives the standard error
        assert abs(result.steady_state_mse[node_id] - exact[i]) <= Z * stderr[i]


def test_the_paper_design_is_mean_square_unstable_from_about_one_percent_loss(paper_designs):
    from dse_engine.baselines.comparison import ComparisonOptions, compare
    from dse_engine.checks.evaluation import Evaluation

    problem, design = paper_designs("gb")
    edges = len(problem.edges)
    evaluation = Evaluation(problem, design.numeric_gains(problem))
    assert evaluation.mean_square(np.full(edges, 0.001)).value < 1
    assert not evaluation.mean_square(np.full(edges, 0.01)).value < 1
    noise = {"process": 0.01, "measurement": 0.1}
    for loss, stable in ((0.001, True), (0.01, False)):
        result = simulate_stochastic(
            problem, design.numeric_gains(problem), 200, StochasticOptions(noise=noise, link_loss=loss)
        )
        assert (result.precision_note is None) == stable
        assert (None in result.exact_lossy_steady_state_mse.values()) != stable
        options = ComparisonOptions(noise=noise, link_loss=loss, steps=200, estimators=["design"])
        compared = compare(problem, {"design": design.numeric_gains(problem)}, options).estimators["design"]
        assert compared.status == "ok" and (compared.message is None) == stable


@pytest.mark.slow
def test_mean_square_stability_is_the_spectral_radius_of_the_second_moment_map(paper_designs):
    from dse_engine.checks.evaluation import Evaluation
    from dse_engine.checks.second_moment import second_moment_map

    problem, design = paper_designs("gb")
    edges = len(problem.edges)
    evaluation = Evaluation(problem, design.numeric_gains(problem))
    for p in (0.001, 0.0095, 0.0105, 0.01):
        stable = evaluation.mean_square(np.full(edges, p)).value < 1
        radius = np.max(
            np.abs(np.linalg.eigvals(second_moment_map(problem, design.numeric_gains(problem), np.full(edges, p))))
        )
        assert (radius < 1) == stable


# --- when the Monte Carlo mean can be trusted ---------------------------------------------------------------------


def all_loss_patterns_map(problem: Problem, gains: Gains, loss: np.ndarray) -> np.ndarray:
    """E[A_θ^{⊗4}] summed over every pattern of lost messages with its probability: the definition itself."""
    import itertools

    from dse_engine.checks.second_moment import loss_operators

    S, changes = loss_operators(problem, gains)
    total = np.zeros((S.shape[0] ** 4,) * 2)
    for pattern in itertools.product((0, 1), repeat=len(changes)):
        probability = np.prod([p if lost else 1 - p for p, lost in zip(loss, pattern, strict=True)])
        A = S + sum((lost * G for lost, G in zip(pattern, changes, strict=True)), np.zeros_like(S))
        total += probability * np.kron(np.kron(A, A), np.kron(A, A))
    return total


def scalar_ring() -> tuple[Problem, Gains]:
    """Three scalar nodes (N·n_x = 3, so the fourth-moment map is 81 × 81), an unstable plant, four edges."""
    problem = Problem.build([[1.1]], [[[1.0]], [[0.0]], [[0.5]]], [("1", "2"), ("2", "3"), ("3", "1"), ("1", "3")])
    W = np.array([[0.6, 0.0, 0.4], [0.5, 0.5, 0.0], [0.3, 0.3, 0.4]])
    gains = Gains(
        W, (np.array([[-0.8]]), np.zeros((1, 1)), np.array([[-0.9]])), tuple(np.zeros((1, 1)) for _ in range(4))
    )
    assert max(abs(np.linalg.eigvals(error_matrix(problem, gains)))) < 1
    return problem, gains


def test_the_fourth_moment_map_is_the_mean_over_every_loss_pattern():
    from dse_engine.checks.fourth_moment import fourth_moment_map

    problem, gains = scalar_ring()
    loss = np.array([0.3, 0.1, 0.5, 0.2])
    assert_allclose(fourth_moment_map(problem, gains, loss), all_loss_patterns_map(problem, gains, loss), atol=1e-14)


def test_the_fourth_moment_test_follows_the_spectral_radius_and_its_bounds():
    from dse_engine.checks.fourth_moment import fourth_moment, fourth_moment_map, necessary_bound, symmetric_part
    from dse_engine.checks.second_moment import second_moment_map

    problem, gains = scalar_ring()
    seen = set()
    for p in (0.0, 0.2, 0.4, 0.6, 0.8):
        loss = np.full(4, p)
        radius = max(abs(np.linalg.eigvals(symmetric_part(fourth_moment_map(problem, gains, loss), 3))))
        second = max(abs(np.linalg.eigvals(second_moment_map(problem, gains, loss))))
        assert second**2 <= radius * (1 + 1e-9)  # Jensen: (E‖e‖²)² ≤ E‖e‖⁴
        assert necessary_bound(problem, gains, loss)[0] <= radius * (1 + 1e-9)
        answer = fourth_moment(problem, gains, loss)
        assert answer.bounded is bool(radius < 1), (p, radius)
        seen.add(answer.bounded)
    assert seen == {True, False}  # both answers were met


def test_a_mean_square_stable_design_can_have_an_unbounded_fourth_moment(paper_designs):
    problem, design = paper_designs("gb")
    gains = design.numeric_gains(problem)
    noise = {"process": 0.01, "measurement": 0.1}
    lossy = simulate_stochastic(problem, gains, 200, StochasticOptions(noise=noise, link_loss=0.001, runs=20))
    data = lossy.model_dump(mode="json")
    # Mean-square stable at 0.1 %: the exact lossy MSE is given, and it exceeds the lossless one.
    assert lossy.precision_note is None
    exact, lossless = data["exact_lossy_steady_state_mse"], data["exact_steady_state_mse"]
    assert all(exact[node] > lossless[node] for node in problem.node_ids)
    # Node 1 hears only node 5 and cannot see λ = 10: 0.001 · 10⁴ ≥ 1, E‖e‖⁴ grows without bound.
    assert (
        "E‖e‖⁴ is unbounded: node '1'" in data["trust_note"]
        and "Trust exact_lossy_steady_state_mse" in data["trust_note"]
    )
    assert all(value > 0 for value in data["steady_state_stderr"].values())
    # At 10⁻⁵ the necessary condition holds (q·ρ⁴ = 0.1) and N·n_x = 25 is beyond the exact test: only a gap
    # beyond four standard errors gives a note.
    calm = simulate_stochastic(problem, gains, 200, StochasticOptions(noise=noise, link_loss=1e-5, runs=20))
    gaps = [
        abs(calm.steady_state_mse[node] - calm.exact_lossy_steady_state_mse[node]) / calm.steady_state_stderr[node]
        for node in problem.node_ids
    ]
    assert (calm.trust_note is None) == (max(gaps) <= 4)


def test_a_mean_far_from_the_exact_value_is_flagged_with_its_standard_errors():
    problem = small_network()
    gains = random_gains(problem, seed=7)
    # A large start and a short horizon: the window t = 10..20 still holds the transient, far above the stationary MSE.
    options = StochasticOptions(noise=NOISE, runs=20, seed=3)
    result = simulate_stochastic(problem, gains, 20, options, x0=[300.0, -300.0], xhat0=np.zeros((3, 2)))
    gaps = {
        node: (result.steady_state_mse[node] - result.exact_steady_state_mse[node]) / result.steady_state_stderr[node]
        for node in problem.node_ids
    }
    far = [node for node, gap in gaps.items() if gap > 4]
    assert far and result.trust_note is not None
    for node in far:
        assert f"'{node}' ({gaps[node]:.3g})" in result.trust_note
    assert "Trust exact_steady_state_mse" in result.trust_note
    assert result.trust_note.startswith("The Monte Carlo mean steady_state_mse is more than 4 standard errors")
    # The same runs long enough: within four standard errors, no note.
    settled = simulate_stochastic(problem, gains, 2000, options.model_copy(update={"runs": 50}))
    assert settled.trust_note is None


def test_the_exact_lossy_mse_beyond_the_dense_size_matches_the_dense_second_moment():
    from dse_engine.checks.evaluation import DENSE_MOMENT_STATES
    from dse_engine.checks.second_moment import noise_input, second_moment_map

    # A ring of 32 scalar nodes (N·n_x = 32 > 30): the simulation takes the matrix-free second-moment map.
    N = 32
    ids = [str(i + 1) for i in range(N)]
    edges = [(ids[i], ids[(i + 1) % N]) for i in range(N)]
    problem = Problem.build([[0.9]], [[[1.0]]] * N, edges, node_ids=ids)
    assert problem.stacked_states > DENSE_MOMENT_STATES
    W = 0.5 * np.eye(N) + 0.5 * np.roll(np.eye(N), -1, axis=1)  # node i averages itself and its predecessor
    gains = Gains(W, tuple(np.array([[-0.3]]) for _ in range(N)), tuple(np.zeros((1, 1)) for _ in range(N)))
    options = StochasticOptions(noise={"process": 0.01, "measurement": 0.1}, link_loss=0.3, runs=2)
    result = simulate_stochastic(problem, gains, 20, options)
    setup = prepare(problem, options, 20)
    T = second_moment_map(problem, gains, setup.loss)
    sigma = np.linalg.solve(np.eye(N * N) - T, noise_input(problem, gains, setup.noise).ravel()).reshape(N, N)
    assert_allclose(list(result.exact_lossy_steady_state_mse.values()), np.diag(sigma), rtol=1e-8)
    assert min(np.diag(sigma)) > max(result.exact_steady_state_mse.values())  # the loss shows
