"""Late messages: the delayed error system against the observer run literally, Monte Carlo and a Kalman filter."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import DesignOptions, Problem, StochasticOptions, design, paper_problem, simulate_stochastic
from dse_engine.checks.delays import delay_figures, delayed_error_system
from dse_engine.checks.evaluation import evaluate, noise_covariance
from dse_engine.checks.information_floor import information_floor_mse
from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.gains import Gains, error_matrix
from dse_engine.model.link_delays import delay_laws, fixed_delays
from dse_engine.simulation.delayed import DelayedRecursion
from dse_engine.simulation.draws import Draws
from dse_engine.simulation.montecarlo import monte_carlo
from dse_engine.studies.changes import apply_change, candidate_changes
from dse_engine.studies.study import study
from dse_engine.synthesis.delay_design import design_for_delays

NOISE = {"process": 0.01, "measurement": 0.1}


def _ring(seed: int, nodes: int = 4, states: int = 2, radius: float = 1.3) -> tuple[Problem, Gains]:
    """A ring with a chord, node i sensing one direction, inputs B; gains of the default design."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((states, states))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    C = [rng.standard_normal((1, states)) for _ in range(nodes)]
    ids = [str(i + 1) for i in range(nodes)]
    edges = [(ids[i], ids[(i + 1) % nodes]) for i in range(nodes)] + [(ids[0], ids[2])]
    B = rng.standard_normal((states, 1))
    problem = Problem.build(A, C, edges, B=B, node_ids=ids, options=DesignOptions(noise=NOISE))
    return problem, design(problem).numeric_gains(problem)


def test_without_delays_the_delayed_system_is_the_error_system():
    problem, gains = _ring(0)
    system = delayed_error_system(problem, gains, [0] * len(problem.edges))
    assert_allclose(system.transition, error_matrix(problem, gains), rtol=0, atol=1e-14)
    assert_allclose(system.noise_covariance(problem.noise), noise_covariance(problem, gains), atol=1e-14)
    figures = delay_figures(problem, gains, [0] * len(problem.edges))
    assert_allclose(figures.node_mse, evaluate(problem, gains).node_mse(), rtol=1e-9)
    assert figures.certified


@pytest.mark.parametrize("delays", [(1, 0, 2, 0, 3), (2, 2, 2, 2, 2)])
def test_the_delayed_system_is_the_observer_run_with_late_messages(delays):
    """Eq. (observer) run literally, node i using A^d x̂_j(t − d) plus the known inputs of those d steps, on a
    stable plant (so that x itself stays small): its errors are the delayed system's z(t)."""
    problem, gains = _ring(1, radius=0.9)
    A, B, C, n, N = problem.A, problem.B, problem.C, problem.n_states, problem.n_nodes
    D, T = max(delays), 25
    rng = np.random.default_rng(5)
    u = rng.standard_normal((T + D, 1))  # u[τ + D] is u(τ), τ = −D…T−1
    w = 0.1 * rng.standard_normal((T + D, n))
    v = 0.1 * rng.standard_normal((T, N))
    x = np.zeros((T + D + 1, n))  # x[τ + D] is x(τ)
    x[0] = rng.standard_normal(n)
    for tau in range(T + D):
        x[tau + 1] = A @ x[tau] + B @ u[tau] + w[tau]
    x_hat = np.zeros((T + D + 1, N, n))
    x_hat[: D + 1] = rng.standard_normal((D + 1, N, n))  # estimates up to t = 0, arbitrary

    def received(j: int, t: int, d: int) -> np.ndarray:
        """A^d x̂_j(t − d) plus the inputs of t − d … t − 1: what node i uses in place of x̂_j(t)."""
        value = x_hat[t - d + D, j]
        for s in range(t - d, t):
            value = A @ value + B @ u[s + D]
        return value

    for t in range(T):
        for i in range(N):
            own = x_hat[t + D, i]
            mixed = gains.W[i, i] * own
            correction = gains.L[i] @ (C[i] @ own - (C[i] @ x[t + D] + v[t, i : i + 1]))
            for k in problem.in_edges[i]:
                j = problem.edges[k][0]
                z = received(j, t, delays[k])
                mixed = mixed + gains.W[i, j] * z
                correction = correction + gains.M[k] @ (z - own)
            x_hat[t + 1 + D, i] = A @ mixed + B @ u[t + D] + correction

    errors = x[:, None, :] - x_hat  # (τ + D, N, n)
    system = delayed_error_system(problem, gains, delays)
    z = np.concatenate([errors[D - k].ravel() for k in range(D + 1)] + [w[D - 1 - s] for s in range(D)])
    for t in range(T):
        noise = np.concatenate([w[t + D], v[t]])
        z = system.transition @ z + system.noise_input @ noise
        assert_allclose(z[: N * n], errors[t + 1 + D].ravel(), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_the_exact_mse_with_delays_agrees_with_monte_carlo(delay):
    problem, gains = _ring(2)
    delays = [delay] * len(problem.edges)
    figures = delay_figures(problem, gains, delays)
    if not figures.stable:  # the default design need not survive the delay: then the one designed for it
        gains = design_for_delays(problem, gains, delays).gains
        figures = delay_figures(problem, gains, delays)
    assert figures.stable and figures.certified
    recursion = DelayedRecursion(problem, gains, delays)
    runs, steps = 10_000, 400
    draws = Draws(problem.noise, np.zeros(len(problem.edges)), runs, steps, seed=delay, width=problem.stacked_states)
    e0 = np.zeros((runs, problem.stacked_states))
    stats = monte_carlo(recursion.advance, recursion.start(e0), np.zeros((runs, problem.n_nodes)), draws, np.inf)
    assert_allclose(stats.steady_state_mse, figures.node_mse, rtol=0.05)


def test_g_b_with_every_message_three_steps_late_gets_a_certified_design():
    """The default design diverges (ρ of the delayed system > 1); the search from it ends with a decay rate
    below 1 proven from the gains."""
    problem = paper_problem("gb")
    gains = design(problem).numeric_gains(problem)
    delays = [3] * len(problem.edges)
    assert not delay_figures(problem, gains, delays).stable
    found = design_for_delays(problem, gains, delays)
    assert found.verified
    assert found.figures.certified_rate < 1
    assert delay_figures(problem, found.gains, delays).certified_rate == found.figures.certified_rate


def _delayed_kalman_floor(problem: Problem, delays) -> dict[str, float]:
    """The floor by the augmented plant (x(t), …, x(t−D)), sensor j seen at copy d(j, i), the hop distances
    computed here by Bellman–Ford with an edge worth 1 + its delay, and the Riccati recursion to its fixed point."""
    n, N = problem.n_states, problem.n_nodes
    floor = {}
    for i in range(N):
        reach = {i: 0}
        for _ in range(N):
            for (j, target), d in zip(problem.edges, delays, strict=True):
                if target in reach and reach[target] + 1 + d < reach.get(j, np.inf):
                    reach[j] = reach[target] + 1 + d
        sensors = [j for j in sorted(reach) if problem.C[j].shape[0]]
        depth = max(reach[j] for j in sensors)
        size = n * (depth + 1)
        A_z = np.zeros((size, size))
        A_z[:n, :n] = problem.A
        A_z[n:, :-n] = np.eye(n * depth)
        rows = [np.zeros((problem.C[j].shape[0], size)) for j in sensors]
        for row, j in zip(rows, sensors, strict=True):
            row[:, reach[j] * n : (reach[j] + 1) * n] = problem.C[j]
        C_z = np.vstack(rows)
        R = np.zeros((C_z.shape[0],) * 2)
        start = 0
        for j in sensors:
            p = problem.C[j].shape[0]
            R[start : start + p, start : start + p] = problem.noise.measurement[j]
            start += p
        Q_z = np.zeros((size, size))
        Q_z[:n, :n] = problem.noise.process
        P = np.eye(size)
        for _ in range(20_000):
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


@pytest.mark.parametrize("delays", [(1, 1, 1, 1, 1), (0, 3, 1, 0, 2)])
def test_the_information_floor_with_delays_is_the_delayed_measurement_kalman_filter(delays):
    problem, _ = _ring(3)
    floor = information_floor_mse(problem, link_delay=delays)
    assert floor == pytest.approx(_delayed_kalman_floor(problem, delays), rel=1e-8)
    undelayed = information_floor_mse(problem)
    assert all(floor[node] >= undelayed[node] for node in floor)


def test_the_floor_with_delays_bounds_the_delayed_mse():
    problem, gains = _ring(4)
    delays = [1] * len(problem.edges)
    figures = delay_figures(problem, gains, delays)
    if not figures.stable:
        gains = design_for_delays(problem, gains, delays).gains
        figures = delay_figures(problem, gains, delays)
    floor = information_floor_mse(problem, link_delay=delays)
    assert all(mse >= floor[node] * (1 - 1e-9) for mse, node in zip(figures.node_mse, problem.node_ids, strict=True))


def test_link_delays_name_the_field_they_reject():
    problem, _ = _ring(0)
    errors: list[FieldError] = []
    field = "options.link_delay"
    laws = delay_laws({"1->2": 2}, problem.node_ids, problem.edges, errors, field)
    assert fixed_delays(laws) == (2, 0, 0, 0, 0)
    delay_laws({"1->3": -1, "2->1": 1, "1->2": 1.5}, problem.node_ids, problem.edges, errors, field)
    delay_laws(True, problem.node_ids, problem.edges, errors, field)
    fields = [error.field for error in errors]
    assert fields == [
        "options.link_delay['1->3']",
        "options.link_delay['2->1']",
        "options.link_delay['1->2']",
        "options.link_delay",
    ]


def test_a_design_for_late_messages_reports_the_delayed_system_and_its_figures_recheck():
    problem = paper_problem("gb")
    result = design(problem, problem.options.model_copy(update={"link_delay": 3}))
    assert result.feasible and result.verification.passed
    gains = result.numeric_gains(problem)
    figures = delay_figures(problem, gains, [3] * len(problem.edges))
    assert figures.certified_rate is not None and figures.certified_rate < 1
    assert result.performance.spectral_radius == pytest.approx(figures.spectral_radius, rel=1e-12)
    assert result.certificate.rate_bound == pytest.approx(figures.certified_rate, rel=1e-12)
    assert result.performance.delayed_states == figures.augmented_states == 4 * 25 + 3 * 5
    assert set(result.performance.link_delay.values()) == {3}
    assert "delayed error system" in result.message
    assert [row.program for row in result.history][-1].startswith("delay_")


def test_min_variance_for_late_messages_lowers_the_delayed_mse_towards_its_floor():
    problem, _ = _ring(6)
    options = problem.options.model_copy(update={"objective": "min_variance", "link_delay": 2})
    result = design(problem, options)
    assert result.feasible
    delays = [2] * len(problem.edges)
    undelayed = design(problem, options.model_copy(update={"link_delay": None})).numeric_gains(problem)
    start = delay_figures(problem, undelayed, delays)
    mse = result.performance.steady_state_mse
    rechecked = delay_figures(problem, result.numeric_gains(problem), delays).node_mse
    assert mse == pytest.approx(dict(zip(problem.node_ids, rechecked, strict=True)), rel=1e-9)
    floor = information_floor_mse(problem, link_delay=delays)
    assert result.performance.information_floor_mse == pytest.approx(floor, rel=1e-12)
    assert sum(floor.values()) <= sum(mse.values()) * (1 + 1e-9)
    if start.stable:
        assert sum(mse.values()) <= start.steady_state_mse * (1 + 1e-9)


def test_link_delay_is_refused_with_link_loss_or_a_rate_and_out_of_range():
    problem, _ = _ring(0)
    for update in ({"link_delay": 2, "link_loss": 0.01}, {"link_delay": 2, "rate": 0.5}, {"link_delay": -1}):
        with pytest.raises(ProblemError) as caught:
            problem.with_options(problem.options.model_copy(update=update))
        assert [error.field for error in caught.value.errors] == ["options.link_delay"]


def test_a_stochastic_simulation_with_late_messages_estimates_the_delayed_mse():
    problem, gains = _ring(2)
    options = StochasticOptions(link_delay={"1->2": 1, "4->1": 2}, runs=2000, seed=3)
    result = simulate_stochastic(problem, gains, 600, options)
    delays = fixed_delays(delay_laws({"1->2": 1, "4->1": 2}, problem.node_ids, problem.edges, []))
    exact = delay_figures(problem, gains, delays).node_mse
    assert result.exact_steady_state_mse == pytest.approx(dict(zip(problem.node_ids, exact, strict=True)), rel=1e-9)
    assert result.steady_state_mse == pytest.approx(result.exact_steady_state_mse, rel=0.05)
    assert result.trust_note is None
    with pytest.raises(ProblemError) as caught:
        simulate_stochastic(problem, gains, 10, StochasticOptions(link_delay=1, link_loss=0.1))
    assert [error.field for error in caught.value.errors] == ["link_delay"]


def test_a_study_of_late_edges_ranks_which_edge_on_time_helps_most():
    """punctual_edge tries each late edge on time; every candidate is designed for its own delays and its MSE
    re-checks from its gains, and the candidates' floors are the floors with their delays."""
    problem, _ = _ring(6)
    late = {"1->2": 2, "2->3": 2, "4->1": 1}
    problem = problem.with_options(problem.options.model_copy(update={"link_delay": late}))
    changes = candidate_changes(problem, ["punctual_edge"])
    assert [(c.source, c.target) for c in changes] == [("1", "2"), ("2", "3"), ("4", "1")]
    document = study(problem, ["punctual-edge"], "min_variance")
    assert {(r.change.source, r.change.target) for r in document.results} == {(c.source, c.target) for c in changes}
    base_floor = sum(information_floor_mse(problem, link_delay=problem.link_delays).values())
    assert document.base.floors.information_floor == pytest.approx(base_floor, rel=1e-12)
    for result in document.results:
        candidate = apply_change(problem, result.change)
        edge = problem.edges.index(
            (problem.node_ids.index(result.change.source), problem.node_ids.index(result.change.target))
        )
        assert candidate.link_delays == tuple(0 if k == edge else d for k, d in enumerate(problem.link_delays))
        gains = Gains.from_document(result.result["gains"], candidate)
        assert result.mse == pytest.approx(
            sum(delay_figures(candidate, gains, candidate.link_delays).node_mse), rel=1e-9
        )
        assert result.floors.information_floor <= base_floor * (1 + 1e-12)
    mses = [r.mse for r in document.results]
    assert mses == sorted(mses)
    assert document.best is not None and "deliver on time" in document.summary
