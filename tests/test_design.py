"""Algorithm 1 and the block-diagonal design, on the paper's example and small hand-made cases."""

from __future__ import annotations

import itertools

import cvxpy as cp
import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import (
    DesignOptions,
    Outcome,
    Problem,
    StopReason,
    design,
    error_matrix,
    simulate,
    verify,
)
from dse_engine.simulation.deterministic import MAX_STEPS


def assert_honest(result) -> None:
    """feasible ⇔ gains present, and then the independent check passed."""
    assert result.feasible == (result.gains is not None)
    if result.feasible:
        assert result.verification.passed
        assert result.verification.spectral_radius < 1
        assert result.verification.lyapunov_min_eigenvalue > 0


def assert_lemma_1(result, problem: Problem, slack: float = 1e-4) -> None:
    """Lemma 1(1): J_k is non-increasing and bounded below by 2·N·n_x (up to solver accuracy)."""
    objectives = [r.objective for r in result.history if r.objective is not None]
    lower = 2 * problem.n_nodes * problem.n_states
    assert result.objective_lower_bound == lower
    for earlier, later in itertools.pairwise(objectives):
        assert later <= earlier * (1 + slack)
    assert all(value >= lower * (1 - slack) for value in objectives)


def assert_errors_vanish(problem: Problem, gains) -> None:
    """Simulate long enough for ρ(S)^t to reach 1e-12 and check the errors are gone.

    Gains with ρ(S) close to 1 (the paper's start gives ρ ≈ 0.997) decay slowly and
    may first grow (S is far from normal), so the horizon follows from ρ.
    """
    rho = verify(problem, gains).spectral_radius
    steps = int(np.ceil(np.log(1e-12) / np.log(rho))) + 100
    norms = simulate(problem, gains, steps, seed=7, max_steps=max(steps, MAX_STEPS)).error_norms
    assert norms[0].max() > 0.1
    assert norms[-1].max() < 1e-8 * norms[0].max()


@pytest.mark.parametrize("case", ["gb", "ga_c4prime"])
def test_paper_cases_the_paper_solves_get_verified_gains(paper_designs, case):
    problem, result = paper_designs(case)
    assert result.outcome is Outcome.FEASIBLE
    assert_honest(result)
    assert_errors_vanish(problem, result.gains)


def test_ring_ga_has_verified_gains_with_a_block_diagonal_lyapunov_function(paper_designs):
    # The paper reports that its Algorithm 1 finds no gains for G_a. The NMI is
    # nevertheless feasible: a block-diagonal Q certifies the gains found here,
    # and the independent check (ρ(S) from the gains, Stein equation) confirms it.
    problem, result = paper_designs("ga")
    assert result.outcome is Outcome.FEASIBLE
    assert result.start == "block_diagonal"
    assert_honest(result)
    assert_errors_vanish(problem, result.gains)


def test_gains_respect_the_structure_of_eq_observer(paper_designs):
    problem, result = paper_designs("gb")
    gains = result.numeric_gains(problem)
    assert_allclose(gains.W.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    for i in range(problem.n_nodes):
        for j in range(problem.n_nodes):
            if i != j and (j, i) not in problem.edges:
                assert gains.W[i, j] == 0
    assert [gain.shape for gain in gains.L] == [(5, c.shape[0]) for c in problem.C]
    assert len(gains.M) == len(problem.edges)


def test_observer_equations_reproduce_the_error_dynamics(paper_designs):
    # The literal observer of eq. (observer), run next to the plant, must give the
    # same errors as e(t+1) = S e(t) while floating point still resolves them: x grows like
    # 10^t and the errors shrink like ρ^t ≈ 0.67^t, so eps·‖x‖ reaches 1e-6·‖e‖ near t = 8.
    problem, result = paper_designs("ga_c4prime")
    simulation = simulate(problem, result.gains, 12, seed=3, trajectories=True, inputs=[0.5, -1.0])
    valid = simulation.trajectory_steps
    assert 5 <= valid < 12
    assert simulation.precision_note is not None
    difference = simulation.x[:, None, :] - simulation.x_hat
    assert_allclose(np.linalg.norm(difference, axis=2), simulation.error_norms[: valid + 1], rtol=1e-6)


def test_block_diagonal_mode_is_one_sdp(paper_designs):
    problem, _ = paper_designs("gb")
    result = design(problem, DesignOptions(lyapunov="block_diagonal"))
    assert result.outcome is Outcome.FEASIBLE
    assert result.iterations == 0
    assert len(result.history) == 1
    assert_honest(result)


@pytest.mark.slow
def test_paper_algorithm_1_on_ga_reports_what_it_did(paper_algorithm_1):
    # Bounded run: after 5 iterations from the paper's start the complementarity
    # gap is still far from zero, so the honest answer is "not found".
    problem, result = paper_algorithm_1("ga", max_iterations=5)
    assert result.start == "lmi"
    assert_lemma_1(result, problem)
    assert_honest(result)
    assert result.outcome is Outcome.NOT_FOUND
    assert result.stop_reason is StopReason.MAX_ITERATIONS
    assert result.iterations == 5
    assert result.history[-1].complementarity_gap > 1
    assert result.verification is not None and not result.verification.passed


def scalar_pair(a: float = 1.2) -> Problem:
    """x(t+1) = a x, node 1 measures x, node 2 measures x/2, edges 1⇄2."""
    return Problem.build([[a]], [[[1.0]], [[0.5]]], [("1", "2"), ("2", "1")])


def test_small_problem_with_the_paper_start():
    problem = scalar_pair()
    result = design(problem, DesignOptions(start="lmi"))
    assert_honest(result)
    assert result.outcome is Outcome.FEASIBLE
    assert_lemma_1(result, problem)
    assert_allclose(verify(problem, result.gains).spectral_radius, result.verification.spectral_radius)


def test_undetectable_problem_is_answered_before_any_sdp():
    # Mode λ = 2 (second state) is measured by nobody.
    problem = Problem.build(np.diag([0.5, 2.0]), [[[1.0, 0.0]], [[1.0, 0.0]]], [("1", "2"), ("2", "1")])
    result = design(problem)
    assert result.outcome is Outcome.NOT_DETECTABLE
    assert result.history == [] and result.gains is None
    assert "λ = 2" in result.message


def test_undetectable_source_component_is_answered_before_any_sdp():
    # (C, A) is detectable, but node 1 hears from no one and cannot see λ = 3.
    problem = Problem.build(np.diag([3.0, 0.5]), [[[0.0, 1.0]], [[1.0, 0.0]]], [("1", "2")])
    result = design(problem)
    assert result.outcome is Outcome.NOT_DETECTABLE
    assert "Source component {1}" in result.message


def test_progress_callback_sees_every_history_row():
    seen = []
    result = design(scalar_pair(), DesignOptions(start="lmi"), on_iteration=seen.append)
    assert seen == result.history


def test_cancellation_is_checked_before_each_sdp():
    calls = []

    def stop_at_second_poll() -> bool:
        calls.append(1)
        return len(calls) >= 2

    result = design(scalar_pair(3.0), DesignOptions(start="lmi"), should_stop=stop_at_second_poll)
    assert result.outcome is Outcome.CANCELLED
    assert result.gains is None
    assert len(calls) == 2  # before the start, and before 𝒫_0
    assert result.iterations == 0 and len(result.history) == 1


def test_solver_failure_mid_run_is_an_outcome_not_a_crash(monkeypatch):
    # cvxpy is a boundary we do not own: make its second solve raise as Clarabel does.
    real_solve = cp.Problem.solve
    calls = []

    def failing_solve(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise cp.error.SolverError("Solver 'CLARABEL' failed.")
        return real_solve(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", failing_solve)
    result = design(scalar_pair(3.0), DesignOptions(start="lmi"))
    assert result.outcome is Outcome.SOLVER_FAILED
    assert "CLARABEL" in result.message and "𝒫_0" in result.message
    assert len(result.history) == 1
    assert result.verification is not None
    assert result.gains is None


def test_error_matrix_of_designed_gains_matches_verification(paper_designs):
    problem, result = paper_designs("gb")
    S = error_matrix(problem, result.gains)
    assert_allclose(np.max(np.abs(np.linalg.eigvals(S))), result.verification.spectral_radius, rtol=1e-12)
    assert_allclose(result.history[-1].spectral_radius, result.verification.spectral_radius, rtol=1e-12)


def test_a_solver_failure_says_what_dse_tried_not_what_cvxpy_advises():
    import cvxpy as cp

    from dse_engine.synthesis.solver import solver_reason

    reason = solver_reason(
        cp.error.SolverError(
            "Solver 'CLARABEL' failed. Try another solver, or solve with verbose=True for more information."
        )
    )
    assert reason == "Solver 'CLARABEL' failed"
    assert "verbose" not in reason
