"""Simulation: error norms from e(t+1) = S e(t), initial states, inputs, and the precision cut."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from dse_engine import Gains, Problem, ProblemError, design, error_matrix, paper_problem, simulate
from dse_engine.simulation.deterministic import MAX_STEPS

UNSTABLE_A = np.array([[1.1, 1.0], [0.0, 0.7]])
STABLE_A = np.array([[0.5, 0.2], [0.0, -0.3]])
B = np.array([[0.0], [1.0]])
CONTRACTION = 0.9


def fully_measured_pair(A: np.ndarray) -> Problem:
    """Two nodes that each measure the whole state, talking both ways."""
    n = A.shape[0]
    return Problem.build(A, [np.eye(n), np.eye(n)], [("1", "2"), ("2", "1")], B=B)


def contracting_gains(problem: Problem, seed: int) -> Gains:
    """Gains with S = diag(K_i), ‖K_i‖₂ = CONTRACTION, for fully measured nodes.

    M_ij = −ϖ_ij A cancels the off-diagonal blocks of W⊗A and L_i = K_i − A sets the
    diagonal ones (rows of W sum to 1), so each node's error obeys e_i(t+1) = K_i e_i(t).
    """
    rng = np.random.default_rng(seed)
    A, N, n = problem.A, problem.n_nodes, problem.n_states
    W = np.zeros((N, N))
    for source, target in problem.edges:
        W[target, source] = rng.uniform(-1, 1)
    W[np.diag_indices(N)] = 1.0 - W.sum(axis=1)
    K = [rng.standard_normal((n, n)) for _ in range(N)]
    return Gains(
        W=W,
        L=tuple(CONTRACTION * k / np.linalg.norm(k, 2) - A for k in K),
        M=tuple(-W[target, source] * A for source, target in problem.edges),
    )


def random_ring(seed: int) -> tuple[Problem, Gains]:
    """Three nodes with one random output each on a ring, with random (not convergent) gains."""
    rng = np.random.default_rng(seed)
    n = 3
    C = [rng.standard_normal((1, n)) for _ in range(3)]
    problem = Problem.build(rng.standard_normal((n, n)), C, [("1", "2"), ("2", "3"), ("3", "1")])
    W = np.array([[0.6, 0.0, 0.4], [0.3, 0.7, 0.0], [0.0, 0.5, 0.5]])
    gains = Gains(
        W=W,
        L=tuple(rng.standard_normal((n, 1)) for _ in range(3)),
        M=tuple(0.3 * rng.standard_normal((n, n)) for _ in range(3)),
    )
    return problem, gains


def exact_errors(S: np.ndarray, e0: np.ndarray, steps: int, n_nodes: int) -> np.ndarray:
    """e(t) = S^t e(0) for t = 0..steps, shaped (steps + 1, N, n)."""
    return np.stack([np.linalg.matrix_power(S, t) @ e0 for t in range(steps + 1)]).reshape(steps + 1, n_nodes, -1)


def test_error_norms_are_those_of_matrix_powers_of_S():
    problem, gains = random_ring(seed=11)
    rng = np.random.default_rng(12)
    x0, xhat0 = rng.standard_normal(3), rng.standard_normal((3, 3))
    steps = 15
    result = simulate(problem, gains, steps, x0=x0, xhat0=xhat0)
    e0 = (x0[None, :] - xhat0).reshape(-1)
    expected = np.linalg.norm(exact_errors(error_matrix(problem, gains), e0, steps, 3), axis=2)
    assert result.error_norms.shape == (steps + 1, 3)
    assert_allclose(result.error_norms, expected, rtol=1e-10)


def test_convergent_gains_contract_every_node_error():
    # e_i(t) = K_i^t e_i(0) with ‖K_i‖₂ = 0.9, so ‖e_i(t)‖ ≤ 0.9^t ‖e_i(0)‖ although A is unstable.
    problem = fully_measured_pair(UNSTABLE_A)
    result = simulate(problem, contracting_gains(problem, seed=1), 60, seed=2)
    bound = CONTRACTION ** np.arange(61)[:, None] * result.error_norms[0]
    assert np.all(result.error_norms <= bound * (1 + 1e-9))
    assert np.all(result.error_norms[-1] < 1e-2 * result.error_norms[0])


def test_one_initial_estimate_is_shared_by_every_node():
    problem, gains = random_ring(seed=3)
    result = simulate(problem, gains, 0, x0=[1.0, 2.0, 3.0], xhat0=[1.0, 0.0, -1.0])
    assert result.error_norms.shape == (1, 3)
    assert_allclose(result.error_norms[0], [np.sqrt(0 + 4 + 16)] * 3, rtol=1e-15)


def test_same_seed_gives_the_same_run_and_another_seed_does_not():
    problem = fully_measured_pair(UNSTABLE_A)
    gains = contracting_gains(problem, seed=4)
    first = simulate(problem, gains, 10, seed=5, trajectories=True)
    again = simulate(problem, gains, 10, seed=5, trajectories=True)
    other = simulate(problem, gains, 10, seed=6, trajectories=True)
    assert_array_equal(first.error_norms, again.error_norms)
    assert_array_equal(first.x, again.x)
    assert_array_equal(first.x_hat, again.x_hat)
    assert not np.allclose(first.x[0], other.x[0])
    assert not np.allclose(first.error_norms, other.error_norms)


def test_given_initial_states_are_used_and_make_the_seed_irrelevant():
    problem = fully_measured_pair(UNSTABLE_A)
    gains = contracting_gains(problem, seed=7)
    x0, xhat0 = [1.0, -2.0], [[0.5, 0.5], [-1.0, 3.0]]
    one = simulate(problem, gains, 5, x0=x0, xhat0=xhat0, seed=1, trajectories=True)
    two = simulate(problem, gains, 5, x0=x0, xhat0=xhat0, seed=2, trajectories=True)
    assert_array_equal(one.x, two.x)
    assert_array_equal(one.x[0], x0)
    assert_array_equal(one.x_hat[0], xhat0)


def test_given_x0_with_drawn_estimates():
    problem = fully_measured_pair(UNSTABLE_A)
    gains = contracting_gains(problem, seed=8)
    one = simulate(problem, gains, 3, x0=[1.0, 1.0], seed=1, trajectories=True)
    two = simulate(problem, gains, 3, x0=[1.0, 1.0], seed=2, trajectories=True)
    assert_array_equal(one.x, two.x)
    assert not np.allclose(one.x_hat[0], two.x_hat[0])


@pytest.mark.parametrize(
    "inputs",
    [[2.5], np.linspace(-1.0, 1.0, 12)[:, None]],
    ids=["constant", "per step"],
)
def test_inputs_move_the_plant_but_not_the_errors(inputs):
    # Every observer adds the same B u(t) that drives the plant, so the errors do not see u;
    # the states shift by δ(t) with δ(0) = 0 and δ(t+1) = A δ(t) + B u(t).
    problem = fully_measured_pair(UNSTABLE_A)
    gains = contracting_gains(problem, seed=9)
    steps = 12
    free = simulate(problem, gains, steps, seed=3, trajectories=True)
    driven = simulate(problem, gains, steps, seed=3, inputs=inputs, trajectories=True)
    u = np.broadcast_to(np.asarray(inputs, dtype=float), (steps, 1))
    shift = np.zeros((steps + 1, 2))
    for t in range(steps):
        shift[t + 1] = UNSTABLE_A @ shift[t] + B @ u[t]
    assert np.abs(shift).max() > 1.0
    assert_allclose(driven.x - free.x, shift, atol=1e-9)
    assert_allclose(driven.x_hat - free.x_hat, np.repeat(shift[:, None, :], 2, axis=1), atol=1e-9)
    assert_array_equal(driven.error_norms, free.error_norms)


def test_trajectories_on_a_stable_plant_agree_with_the_error_dynamics():
    problem = fully_measured_pair(STABLE_A)
    gains = contracting_gains(problem, seed=10)
    steps = 40
    result = simulate(problem, gains, steps, seed=4, inputs=[1.0], trajectories=True)
    assert result.precision_note is None
    assert result.trajectory_steps == steps
    assert result.x.shape == (steps + 1, 2) and result.x_hat.shape == (steps + 1, 2, 2)
    for t in range(steps):
        assert_allclose(result.x[t + 1], STABLE_A @ result.x[t] + B @ [1.0], atol=1e-12)
    e0 = (result.x[0][None, :] - result.x_hat[0]).reshape(-1)
    expected = exact_errors(error_matrix(problem, gains), e0, steps, 2)
    assert_allclose(result.x[:, None, :] - result.x_hat, expected, atol=1e-9 * np.abs(e0).max())


def paper_deadbeat_gains(problem: Problem) -> Gains:
    """Gains on the paper's ring with S⁵ = 0 (see test_verification), averaging neighbours.

    With ϖ_ii = ϖ_ij = 1/2, M_ij = A − a_i e_i e_iᵀ − A/2 keeps the same S; the literal observer
    then adds terms of size ‖x‖, so its rounding is ~eps·10^t while the true error is zero.
    """
    A, N, n = problem.A, problem.n_nodes, problem.n_states
    a, unit = np.diag(A), np.eye(n)
    W = 0.5 * np.eye(N)
    for source, target in problem.edges:
        W[target, source] = 0.5
    return Gains(
        W=W,
        L=tuple(-a[i] * unit[:, [i]] for i in range(N)),
        M=tuple(A - a[i] * np.outer(unit[i], unit[i]) - 0.5 * A for _, i in problem.edges),
    )


def test_trajectories_on_the_paper_plant_are_cut_where_precision_is_lost():
    # x(t) grows like 10^t while the true error is exactly zero from t = 5 on: from then on
    # x − x̂_i, taken from two simulated states, is pure rounding (≈ eps·‖x(t)‖), infinitely
    # larger relative to the error it should show. The trajectories are trusted up to t = 4.
    problem = paper_problem("ga")
    gains = paper_deadbeat_gains(problem)
    steps = 40
    result = simulate(problem, gains, steps, seed=0, trajectories=True)
    assert result.error_norms.shape == (steps + 1, 5)
    assert np.all(result.error_norms[5:] <= 1e-9 * result.error_norms[0].max())
    assert result.precision_note is not None
    assert result.trajectory_steps == 4
    valid = result.trajectory_steps
    assert result.x.shape == (valid + 1, 5)
    assert result.x_hat.shape == (valid + 1, 5, 5)
    assert f"at step {valid + 1}" in result.precision_note
    assert f"up to step {valid} only" in result.precision_note
    trusted = np.linalg.norm(result.x[:, None, :] - result.x_hat, axis=2)
    assert_allclose(trusted, result.error_norms[: valid + 1], rtol=1e-6)


def test_trajectories_are_only_computed_when_asked():
    problem = fully_measured_pair(UNSTABLE_A)
    result = simulate(problem, contracting_gains(problem, seed=12), 4, seed=0)
    assert result.x is None and result.x_hat is None and result.trajectory_steps is None
    data = json.loads(json.dumps(result.to_dict()))
    assert set(data) == {"steps", "error_norms", "trajectories", "precision_note"} and data["trajectories"] is None
    assert list(data["error_norms"]) == ["1", "2"]
    assert_allclose(data["error_norms"]["2"], result.error_norms[:, 1], rtol=0)


def test_trajectories_appear_in_the_dictionary():
    problem = fully_measured_pair(STABLE_A)
    result = simulate(problem, contracting_gains(problem, seed=13), 3, seed=0, trajectories=True)
    trajectories = json.loads(json.dumps(result.to_dict()))["trajectories"]
    assert trajectories["steps"] == 3
    assert_allclose(trajectories["x"], result.x, rtol=0)
    assert_allclose(trajectories["x_hat"]["1"], result.x_hat[:, 0, :], rtol=0)


@pytest.mark.parametrize(
    ("arguments", "field"),
    [
        ({"x0": [1.0, 2.0, 3.0]}, "x0"),
        ({"xhat0": [1.0]}, "xhat0"),
        ({"xhat0": [[1.0, 2.0]] * 3}, "xhat0"),
        ({"xhat0": [[1.0, 2.0, 3.0]] * 2}, "xhat0"),
        ({"inputs": [1.0, 2.0]}, "input"),
        ({"inputs": np.ones((4, 1))}, "input"),
        ({"steps": -1}, "steps"),
        ({"steps": MAX_STEPS + 1}, "steps"),
    ],
    ids=[
        "x0 length",
        "xhat0 length",
        "xhat0 rows",
        "xhat0 columns",
        "input width",
        "input rows",
        "negative steps",
        "too many steps",
    ],
)
def test_bad_shapes_name_the_argument(arguments, field):
    problem = fully_measured_pair(UNSTABLE_A)
    gains = contracting_gains(problem, seed=14)
    keywords = {"steps": 5, **arguments}
    with pytest.raises(ProblemError) as raised:
        simulate(problem, gains, **keywords)
    assert [error.field for error in raised.value.errors] == [field]
    assert str(raised.value).startswith(field)


def test_several_bad_arguments_are_reported_together():
    problem = fully_measured_pair(UNSTABLE_A)
    with pytest.raises(ProblemError) as raised:
        simulate(problem, contracting_gains(problem, seed=15), 5, x0=[1.0], inputs=[[1.0]] * 2)
    assert [error.field for error in raised.value.errors] == ["x0", "input"]


@pytest.mark.parametrize("x0", [[[1.0, 2.0], [3.0]], ["a", "b"]], ids=["ragged", "text"])
def test_malformed_x0_is_a_problem_error_naming_it(x0):
    problem = fully_measured_pair(UNSTABLE_A)
    with pytest.raises(ProblemError) as raised:
        simulate(problem, contracting_gains(problem, seed=16), 5, x0=x0)
    assert [error.field for error in raised.value.errors] == ["x0"]


def test_a_negative_seed_is_refused_by_name():
    problem = paper_problem("gb")
    gains = design(problem).gains
    with pytest.raises(ProblemError) as caught:
        simulate(problem, gains, 5, seed=-1)
    assert [error.field for error in caught.value.errors] == ["seed"]
