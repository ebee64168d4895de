"""The information floor: a lower bound on every design's MSE, checked against two independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import ComparisonOptions, DesignOptions, Problem, compare, design, paper_problem
from dse_engine.checks import information_floor as floor_module
from dse_engine.checks.information_floor import InformationFloorError, hop_distances, information_floor_mse
from dse_engine.checks.performance import centralized_kalman_mse, performance
from dse_engine.model.gains import as_gains

NOISE = {"process": 0.01, "measurement": 0.1}


def _ring(A, C, noise=NOISE, extra=()):
    ids = [str(k + 1) for k in range(len(C))]
    edges = [(ids[k], ids[(k + 1) % len(C)]) for k in range(len(C))] + list(extra)
    return Problem.build(np.asarray(A, float), [np.atleast_2d(c) for c in C], edges, options=DesignOptions(noise=noise))


def _random_problem(rng, N, n, radius):
    A = rng.standard_normal((n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    C = [np.eye(n)[[k % n]] for k in range(N)]  # node k measures state k mod n
    return _ring(A, C)


def _paper(case):
    return paper_problem(case).with_options(DesignOptions(noise=NOISE))


def _augmented_floor(problem: Problem) -> dict[str, float]:
    """The floor by the augmented plant z = (x(t), …, x(t−D)): a Riccati equation of size n(D + 1) per node."""
    n = problem.n_states
    floor = {}
    for i, reach in enumerate(hop_distances(problem)):
        sensors = [j for j in sorted(reach) if problem.C[j].shape[0]]
        depth = max((reach[j] for j in sensors), default=0)
        size = n * (depth + 1)
        A_z = np.zeros((size, size))
        A_z[:n, :n] = problem.A
        A_z[n:, :-n] = np.eye(n * depth)
        C_z = np.zeros((sum(problem.C[j].shape[0] for j in sensors), size))
        row = 0
        for j in sensors:  # sensor j sees copy d(j, i)
            p = problem.C[j].shape[0]
            C_z[row : row + p, reach[j] * n : (reach[j] + 1) * n] = problem.C[j]
            row += p
        Q_z = np.zeros((size, size))
        Q_z[:n, :n] = problem.noise.process
        R = np.zeros((C_z.shape[0], C_z.shape[0]))
        row = 0
        for j in sensors:
            p = problem.C[j].shape[0]
            R[row : row + p, row : row + p] = problem.noise.measurement[j]
            row += p
        # The Riccati recursion from P = I to its fixed point: scipy's DARE loses digits here (G_a's floor at
        # node 1 is 10⁹ against entries of 10⁻² elsewhere in P: 8·10⁻⁷ relative off).
        P = np.eye(size)
        for _ in range(5000):
            K = np.linalg.solve(C_z @ P @ C_z.T + R, C_z @ P).T
            J = np.eye(size) - K @ C_z
            following = A_z @ (J @ P @ J.T + K @ R @ K.T) @ A_z.T + Q_z
            following = (following + following.T) / 2
            done = np.max(np.abs(following - P)) <= 1e-15 * np.max(np.abs(P))
            P = following
            if done:
                break
        floor[problem.node_ids[i]] = float(np.trace(P[:n, :n]))
    return floor


def _batch_floor(problem: Problem, horizon: int, x0_covariance) -> dict[str, float]:
    """tr Cov(x(T) | y_j(τ), 0 ≤ τ ≤ T − 1 − d(j, i)) by Gaussian conditioning on the joint covariance, T = horizon."""
    A, n, noise = problem.A, problem.n_states, problem.noise
    # ξ = (x(0), w(0), …, w(T − 1)); x(t) = Φ_t ξ
    Phi = [np.hstack([np.eye(n), np.zeros((n, n * horizon))])]
    for t in range(horizon):
        step = A @ Phi[-1]
        step[:, n * (t + 1) : n * (t + 2)] += np.eye(n)
        Phi.append(step)
    xi = np.zeros((n * (horizon + 1),) * 2)
    xi[:n, :n] = x0_covariance
    for t in range(horizon):
        xi[n * (t + 1) : n * (t + 2), n * (t + 1) : n * (t + 2)] = noise.process
    floor = {}
    for i, reach in enumerate(hop_distances(problem)):
        rows, blocks = [], []
        for j in sorted(reach):
            for tau in range(horizon - reach[j]):
                rows.append(problem.C[j] @ Phi[tau])
                blocks.append(noise.measurement[j])
        Y = np.vstack(rows)
        V = np.zeros((Y.shape[0],) * 2)
        k = 0
        for block in blocks:
            V[k : k + block.shape[0], k : k + block.shape[0]] = block
            k += block.shape[0]
        X = Phi[horizon]
        cross = X @ xi @ Y.T
        conditional = X @ xi @ X.T - cross @ np.linalg.solve(Y @ xi @ Y.T + V, cross.T)
        floor[problem.node_ids[i]] = float(np.trace(conditional))
    return floor


def test_hop_distances_of_the_paper_ring():
    distances = hop_distances(paper_problem("ga"))  # 1→2→3→4→5→1
    assert distances[0] == {0: 0, 4: 1, 3: 2, 2: 3, 1: 4}


@pytest.mark.parametrize("case", ["gb", "ga_c4prime"])
def test_with_every_distance_zero_it_is_the_centralised_floor(case, monkeypatch):
    """d ≡ 0 with the same timing (every y_j(t − 1) at every node) is the existing centralised predictor."""
    problem = _paper(case)
    monkeypatch.setattr(
        floor_module, "hop_distances", lambda p, link_delay=None: [dict.fromkeys(range(p.n_nodes), 0)] * p.n_nodes
    )
    floor = information_floor_mse(problem)
    central = centralized_kalman_mse(problem)
    for node_id in problem.node_ids:
        assert floor[node_id] == pytest.approx(central[node_id], rel=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_with_every_distance_zero_on_random_problems(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    problem = _random_problem(rng, N=3, n=3, radius=[0.8, 1.3, 2.0, 0.95][seed])
    monkeypatch.setattr(
        floor_module, "hop_distances", lambda p, link_delay=None: [dict.fromkeys(range(p.n_nodes), 0)] * p.n_nodes
    )
    floor = information_floor_mse(problem)
    central = centralized_kalman_mse(problem)
    assert_allclose(list(floor.values()), list(central.values()), rtol=1e-9)


@pytest.mark.parametrize("case", ["gb", "ga_c4prime", "ga"])
def test_matches_the_augmented_riccati_equation(case):
    problem = _paper(case)
    floor = information_floor_mse(problem)
    augmented = _augmented_floor(problem)
    assert_allclose([floor[k] for k in problem.node_ids], [augmented[k] for k in problem.node_ids], rtol=1e-7)


@pytest.mark.parametrize("radius", [0.9, 1.15])
def test_matches_gaussian_conditioning_on_a_long_window(radius):
    rng = np.random.default_rng(3)
    A = rng.standard_normal((2, 2))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    # a path 1 → 2 → 3 and back 3 → 1: distances up to 2; node 2 has no sensor
    problem = _ring(A, [[1.0, 0.0], np.zeros((0, 2)), [0.0, 1.0]])
    floor = information_floor_mse(problem)
    # 30 steps: the window's influence of x(0) has died out to 10⁻¹⁰; much longer ones make the joint
    # covariance of an unstable plant's measurements too ill-conditioned to condition on (10⁻⁴ off at 80).
    batch = _batch_floor(problem, horizon=30, x0_covariance=np.eye(2))
    assert_allclose([floor[k] for k in problem.node_ids], [batch[k] for k in problem.node_ids], rtol=1e-6)


def test_scalar_closed_form():
    """a = 2, c = r = 1, q = 0: the centralised P solves P = 4P/(P + 1), P = 3; one hop later it is a²P = 12."""
    problem = Problem.build(
        np.array([[2.0]]),
        [np.array([[1.0]]), np.zeros((0, 1))],
        [("1", "2"), ("2", "1")],
        options=DesignOptions(noise={"process": 0.0, "measurement": 1.0}),
    )
    assert information_floor_mse(problem) == pytest.approx({"1": 3.0, "2": 12.0}, rel=1e-12)


def test_a_node_no_sensor_reaches_has_the_open_loop_covariance():
    A = np.diag([0.5, 0.8])
    problem = Problem.build(A, [np.eye(2), np.zeros((0, 2))], [("2", "1")], options=DesignOptions(noise=NOISE))
    floor = information_floor_mse(problem)
    assert floor["2"] == pytest.approx(0.01 / (1 - 0.25) + 0.01 / (1 - 0.64), rel=1e-12)


@pytest.mark.parametrize("case", ["gb", "ga_c4prime"])
def test_between_the_centralised_floor_and_one_hop_saved(case):
    problem = _paper(case)
    floor = information_floor_mse(problem)
    forwarded = information_floor_mse(problem, hops_saved=1)
    central = centralized_kalman_mse(problem)
    for node_id in problem.node_ids:
        assert central[node_id] * (1 - 1e-9) <= forwarded[node_id] <= floor[node_id] * (1 + 1e-9)


def _designs():
    for case in ("gb", "ga_c4prime"):
        yield case, paper_problem(case)
    rng = np.random.default_rng(11)
    for N, n, radius in ((3, 2, 0.9), (3, 2, 1.4), (4, 2, 1.8), (4, 3, 1.2)):
        yield f"random N={N} n={n} ρ(A)={radius}", _random_problem(rng, N, n, radius)


@pytest.mark.parametrize("objective", ["feasible", "min_variance"])
def test_no_design_is_below_the_floor(objective):
    found = 0
    for name, problem in _designs():
        problem = problem.with_options(DesignOptions(objective=objective, noise=NOISE))
        result = design(problem)
        if result.gains is None:
            continue
        found += 1
        mse, floor = result.performance.steady_state_mse, result.performance.information_floor_mse
        assert floor == information_floor_mse(problem)
        for node_id in problem.node_ids:
            assert mse[node_id] >= floor[node_id] * (1 - 1e-9), (name, node_id, mse[node_id], floor[node_id])
    assert found >= 4


def test_performance_without_noise_has_no_floor():
    problem = paper_problem("gb")
    with pytest.raises(InformationFloorError, match="needs noise"):
        information_floor_mse(problem)
    result = design(problem)
    assert result.performance.information_floor_mse is None
    with_noise = problem.with_options(DesignOptions(noise=NOISE))
    figures = performance(with_noise, as_gains(with_noise, result.gains))
    assert figures.information_floor_mse == information_floor_mse(with_noise)


def test_an_unstable_mode_no_sensor_that_reaches_a_node_detects():
    A = np.diag([1.5, 0.5])
    # node 1 sees the unstable x_1 but sends nothing: node 2 cannot estimate it
    problem = Problem.build(A, [np.eye(2)[[0]], np.eye(2)[[1]]], [("2", "1")], options=DesignOptions(noise=NOISE))
    with pytest.raises(InformationFloorError, match="node '2' has no finite floor"):
        information_floor_mse(problem)


def test_a_noise_free_sensor_has_no_floor():
    problem = paper_problem("gb").with_options(DesignOptions(noise={"process": 0.01, "measurement": {"1": 0.1}}))
    with pytest.raises(InformationFloorError, match="singular"):
        information_floor_mse(problem)
    assert centralized_kalman_mse(problem) is None  # the same rule as the centralised floor


def test_above_the_step_limit_it_is_refused(monkeypatch):
    problem = _paper("gb")  # five nodes: at least five steps
    monkeypatch.setattr(floor_module, "MAX_FLOOR_STEPS", 2)
    with pytest.raises(InformationFloorError, match="above the limit of 2"):
        information_floor_mse(problem)


def test_a_hundred_stacked_states_with_distances_up_to_19():
    rng = np.random.default_rng(5)
    problem = _random_problem(rng, N=20, n=5, radius=1.1)  # a ring: distances up to 19, n(D + 1) = 100
    floor = information_floor_mse(problem)
    assert information_floor_mse(problem) == floor
    central = centralized_kalman_mse(problem)
    assert all(floor[k] >= central[k] * (1 - 1e-9) for k in problem.node_ids)


def test_a_comparison_shows_the_floor_beside_the_centralised_one():
    problem = paper_problem("gb")
    result = design(problem.with_options(DesignOptions(objective="min_variance", noise=NOISE)))
    options = ComparisonOptions(runs=20, steps=300, seed=1, noise=NOISE, estimators=["design", "centralized_kalman"])
    comparison = compare(problem, {"design": result.gains}, options)
    floor = comparison.information_floor
    assert floor.per_node == information_floor_mse(_paper("gb")) and floor.message is None
    assert floor.mean == pytest.approx(np.mean(list(floor.per_node.values())), rel=1e-12)
    rows = {row.estimator: row for row in comparison.summary}
    assert rows["design"].ratio_to_information_floor == pytest.approx(rows["design"].mean_mse / floor.mean)
    assert rows["centralized_kalman"].ratio_to_information_floor < 1  # it has every measurement at once
    data = comparison.model_dump(mode="json")
    assert set(data["information_floor"]) == {"per_node", "mean", "message"}


def test_a_comparison_says_why_there_is_no_floor():
    problem = Problem.build(
        np.diag([1.5, 0.5]), [np.eye(2)[[0]], np.eye(2)[[1]]], [("2", "1")], options=DesignOptions(noise=NOISE)
    )
    options = ComparisonOptions(runs=2, steps=20, estimators=["centralized_kalman"])
    floor = compare(problem, {}, options).information_floor
    assert floor.per_node is None and floor.mean is None and "node '2' has no finite floor" in floor.message
