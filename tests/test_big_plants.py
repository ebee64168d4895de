"""Plants whose nodes carry tens of states: the start without an SDP, the scalable descent, the Stein pair.

What dse promises here: the fixed point of the best linear unbiased combination is what it says (on one node,
the centralised steady-state Kalman predictor; on a network, its recursion's P is the exact error covariance of
its own gains), a design from it is verified like any other, and at N·n_x > 100 ``min_variance`` and the default
design run no SDP when its gains verify, with an exact MSE within 1 % of the information floor on
relative-measurement formations.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from dse_engine import DesignLimits, DesignOptions, ProblemLimits, design
from dse_engine.checks.evaluation import noise_covariance
from dse_engine.checks.information_floor import information_floor_mse
from dse_engine.checks.stein import stein_pair
from dse_engine.checks.verification import error_dynamics, verify
from dse_engine.errors import ProblemError
from dse_engine.model.gains import Gains
from dse_engine.model.options import NoiseSpec
from dse_engine.model.problem import Problem
from dse_engine.synthesis.blue import blue_fixed_point
from dse_engine.synthesis.descent import descend
from dse_engine.synthesis.ladder import Program, plan
from dse_engine.synthesis.structured_gains import StructuredGains
from dse_engine.synthesis.variance_descent import _BlockMetric, _metric, _node_blocks, _stein_pair

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from big_plants import coupled_chain, relative_chain, relative_ring

SDP_PROGRAMS = {program for program in Program if program not in (Program.BLUE_START, Program.MIN_VARIANCE_DESCENT)}


def exact_mse(problem: Problem, gains) -> float:
    S = error_dynamics(problem, gains).S
    return float(np.trace(solve_discrete_lyapunov(S, noise_covariance(problem, gains))))


@pytest.mark.parametrize("size", [40, 150])  # below and above the blocked solver's block size
def test_the_stein_pair_solves_both_equations_and_gives_the_eigenvalues(size):
    rng = np.random.default_rng(size)
    S = rng.standard_normal((size, size))
    S *= 0.9 / np.max(np.abs(np.linalg.eigvals(S)))
    V = rng.standard_normal((size, size))
    V = V @ V.T
    W = np.eye(size)
    sigma, X, eigenvalues = stein_pair(S, V, W)
    assert_allclose(sigma, solve_discrete_lyapunov(S, V), rtol=1e-8, atol=1e-8 * np.abs(sigma).max())
    assert_allclose(X, solve_discrete_lyapunov(S.T, W), rtol=1e-8, atol=1e-8 * np.abs(X).max())
    assert_allclose(np.sort_complex(eigenvalues), np.sort_complex(np.linalg.eigvals(S)), atol=1e-9)


def test_on_one_node_the_fixed_point_is_the_steady_state_kalman_predictor():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4))
    A *= 1.2 / np.max(np.abs(np.linalg.eigvals(A)))  # unstable, so the start is not trivially stable
    C = rng.standard_normal((2, 4))
    noise = NoiseSpec(process=0.5, measurement=0.2)
    problem = Problem.build(A, [C], [], options=DesignOptions(noise=noise))
    found = blue_fixed_point(problem)
    assert found.converged
    predictor = solve_discrete_are(A.T, C.T, 0.5 * np.eye(4), 0.2 * np.eye(2))  # the predictor's P (DARE)
    assert exact_mse(problem, found.gains) == pytest.approx(np.trace(predictor), rel=1e-8)


def test_on_a_network_the_fixed_point_is_the_exact_covariance_of_its_own_gains():
    problem = relative_chain(5)  # N·n_x = 50
    found = blue_fixed_point(problem)
    assert found.converged
    assert verify(problem, found.gains).passed
    # the recursion's fixed point P satisfies P = S P Sᵀ + V for the S and V of the gains it returns
    S = error_dynamics(problem, found.gains).S
    exact = solve_discrete_lyapunov(S, noise_covariance(problem, found.gains))
    assert_allclose(found.covariance, exact, rtol=1e-7, atol=1e-7 * np.abs(exact).max())
    floor = sum(information_floor_mse(problem).values())
    mse = exact_mse(problem, found.gains)
    assert floor * (1 - 1e-9) <= mse <= 1.01 * floor


def test_the_block_metric_operator_applies_the_dense_metric():
    problem = relative_ring(4)
    gains = blue_fixed_point(problem).gains
    vector = StructuredGains(problem, gains.W)
    theta = vector.pack(gains)
    dense = _metric(problem, vector, theta)
    covariance, adjoint, _ = _stein_pair(problem, gains, vector.error_matrix(gains))
    operator = _BlockMetric.of(_node_blocks(problem, vector, covariance, adjoint))
    v = np.random.default_rng(0).standard_normal(theta.size)
    assert_allclose(operator(v), dense @ v, rtol=1e-8, atol=1e-10 * np.abs(dense @ v).max())


def test_limited_memory_descent_with_an_operator_metric_minimises_a_quadratic():
    rng = np.random.default_rng(1)
    H = rng.standard_normal((60, 60))
    H = H @ H.T + 60 * np.eye(60)
    b = rng.standard_normal(60)
    diagonal = np.diag(H)

    def objective(x):
        return 0.5 * x @ H @ x - b @ x, H @ x - b

    report = descend(objective, np.zeros(60), metric=lambda v: v / diagonal, memory=8, tolerance=1e-10)
    assert_allclose(report.theta, np.linalg.solve(H, b), rtol=1e-6)
    with pytest.raises(ValueError, match="operator needs memory"):
        descend(objective, np.zeros(60), metric=lambda v: v)


def test_min_variance_above_100_states_starts_from_the_fixed_point_and_runs_no_sdp():
    problem = relative_ring(8)  # N·n_x = 128, 16 states per node
    problem = problem.with_options(problem.options.model_copy(update={"objective": "min_variance"}))
    ladder = plan(problem)
    assert ladder.programs[0] is Program.BLUE_START
    result = design(problem)
    assert result.outcome == "feasible", result.message
    assert {row.program for row in result.history} <= {"blue_start", "min_variance_descent"}
    assert result.verification.passed
    floor = sum(result.performance.information_floor_mse.values())
    assert floor * (1 - 1e-9) <= sum(result.performance.steady_state_mse.values()) <= 1.01 * floor
    assert verify(problem, Gains.from_document(result.gains, problem)).passed


def test_the_default_design_with_many_states_per_node_runs_no_sdp():
    problem = relative_ring(10)  # N·n_x = 200, 20 states per node
    problem = problem.with_options(problem.options.model_copy(update={"noise": None}))
    ladder = plan(problem)
    assert ladder.programs[0] is Program.BLUE_START
    assert "unit noise" in ladder.rungs[0].reason
    result = design(problem)
    assert result.outcome == "feasible", result.message
    assert [row.program for row in result.history] == ["blue_start"]
    assert result.start == "blue_start"
    assert verify(problem, Gains.from_document(result.gains, problem)).passed


def test_where_the_recursion_does_not_converge_the_plan_falls_back_to_an_sdp_and_says_so():
    problem = coupled_chain(5, 10)  # lightly damped oscillators, positions measured: the recursion diverges
    problem = problem.with_options(problem.options.model_copy(update={"noise": None}))
    result = design(problem)
    first = result.history[0]
    assert first.program == "blue_start" and first.solver_status == "uncertified"
    assert "did not converge" in first.note and "fail the independent verification" in first.note
    assert result.outcome == "feasible", result.message
    assert result.history[-1].program == "factor_width"
    assert "factor" in result.start
    assert verify(problem, Gains.from_document(result.gains, problem)).passed


def test_a_plant_of_3200_stacked_states_is_accepted_and_planned_where_a_program_fits():
    ring = relative_ring(40)  # 40 nodes × 80 states
    problem = Problem.build(
        ring.A,
        list(ring.C),
        [(ring.node_ids[j], ring.node_ids[i]) for j, i in ring.edges],
        node_ids=ring.node_ids,
        options=ring.options.model_copy(update={"objective": "min_variance"}),
        limits=ProblemLimits(),
    )
    assert problem.stacked_states == 3200
    limits = DesignLimits(memory_budget_mb=8000)
    ladder = plan(problem, limits=limits)
    first = ladder.rungs[0]
    assert first.program is Program.BLUE_START and first.skipped is None
    assert first.footprint.memory_mb < limits.memory_budget_mb
    assert all(rung.skipped for rung in ladder.rungs if rung.certificate == "factor_width")
    with pytest.raises(ProblemError) as refused:  # the rate search has only SDPs, none of which fits
        plan(problem.with_options(problem.options.model_copy(update={"objective": "fastest"})), limits=limits)
    (error,) = refused.value.errors
    assert error.field == "options" and "memory budget" in error.message


def test_where_the_recursion_fails_and_no_sdp_fits_a_stable_plant_gets_the_open_loop_start():
    problem = coupled_chain(5, 10)  # ρ(A) = 0.995
    problem = problem.with_options(problem.options.model_copy(update={"noise": None}))
    result = design(problem, limits=DesignLimits(memory_budget_mb=200))
    assert result.outcome == "feasible", result.message
    statuses = {row.program: row.solver_status for row in result.history}
    assert statuses["blue_start"] == "uncertified" and statuses["open_loop"] == "certified"
    assert {statuses[program] for program in statuses if program not in ("blue_start", "open_loop")} == {"skipped"}
    gains = Gains.from_document(result.gains, problem)
    assert verify(problem, gains).passed
    assert all(not np.any(gain) for gain in gains.L)  # no measurement gains: S = W⊗A, whose ρ is ρ(A)
    assert verify(problem, gains).spectral_radius == pytest.approx(np.max(np.abs(np.linalg.eigvals(problem.A))))


def test_where_nothing_verifies_and_no_sdp_fits_the_result_says_what_was_not_run():
    problem = coupled_chain(5, 10, damping=-0.02)  # slightly unstable: no open-loop start
    problem = problem.with_options(problem.options.model_copy(update={"noise": None}))
    result = design(problem, limits=DesignLimits(memory_budget_mb=200))
    assert result.outcome == "not_found"
    assert [row.solver_status for row in result.history][1:] == ["skipped"] * (len(result.history) - 1)
    assert "Not run: factor_width" in result.message and "memory budget" in result.message


def test_min_variance_descends_from_the_open_loop_start_where_the_recursion_fails():
    problem = coupled_chain(6, 10)  # N·n_x = 120, lightly damped oscillators: the recursion diverges
    problem = problem.with_options(problem.options.model_copy(update={"objective": "min_variance"}))
    result = design(problem)
    assert [row.program for row in result.history] == ["blue_start", "open_loop", "min_variance_descent"]
    assert result.outcome == "feasible" and result.verification.passed
    floor = sum(result.performance.information_floor_mse.values())
    assert floor * (1 - 1e-9) <= sum(result.performance.steady_state_mse.values()) <= 1.01 * floor


def test_noise_free_measurements_at_a_node_still_give_a_verified_start():
    ring = relative_ring(5)
    noise = NoiseSpec(process=1.0, measurement={"1": 0.0, "2": 1.0, "3": 1.0, "4": 1.0, "5": 1.0})
    problem = ring.with_options(ring.options.model_copy(update={"noise": noise}))
    found = blue_fixed_point(problem)
    assert found.converged and verify(problem, found.gains).passed
