"""The block factor-width-two design: its certificate, its verification, what it refuses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import block_diag

from dse_engine import DesignLimits, DesignOptions, Problem, design, error_matrix, paper_problem, verify
from dse_engine.checks.performance import mse_bound, noise_covariance, steady_state_covariance
from dse_engine.checks.verification import certified_rate, lyapunov_decrease
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.factor_width import design_factor_width, fastest_factor_width
from dse_engine.synthesis.solver import SolveReport

SOLVER_ACCURACY = 1e-6  # what a constraint on a solver's matrix may miss by, relative to the matrix's largest entry


def certificate_matrix(problem: Problem, Q: np.ndarray, S: np.ndarray, rate: float) -> np.ndarray:
    """𝕄 = [[rate²Q, (QS)ᵀ], [QS, Q]], the block-diagonal LMI's matrix, from numbers alone."""
    QS = Q @ S
    return np.block([[rate**2 * Q, QS.T], [QS, Q]])


def solved(problem: Problem, rate: float | None = None) -> BlockProgram:
    program = BlockProgram(problem, cone="factor_width", rate=rate)
    assert program.solve().usable
    return program


@pytest.mark.parametrize("rate", [None, 0.8])
def test_the_pieces_are_psd_and_sum_to_the_block_diagonal_lmi(rate):
    """Σ E_abᵀ X_ab E_ab = 𝕄 − margin·I with every X_ab ⪰ 0: the factor-width certificate is a full one."""
    problem = paper_problem("gb")
    program = solved(problem, rate)
    n, N = problem.n_states, problem.n_nodes
    point = program.iterate()
    M = certificate_matrix(problem, point.Q, error_matrix(problem, point.gains), program.rate)
    total = np.zeros_like(M)
    for a, b, piece in program.pieces:
        X = piece.value
        assert np.linalg.eigvalsh((X + X.T) / 2)[0] > -SOLVER_ACCURACY * np.abs(X).max()
        rows = np.r_[a * n : (a + 1) * n, b * n : (b + 1) * n]
        total[np.ix_(rows, rows)] += X
    scale = np.abs(M).max()
    assert np.abs(total - (M - problem.options.margin * np.eye(2 * N * n))).max() < SOLVER_ACCURACY * scale
    # hence the block-diagonal LMI holds with the same Q and gains
    assert np.linalg.eigvalsh((M + M.T) / 2)[0] > -SOLVER_ACCURACY * scale
    assert all(np.linalg.eigvalsh(point.Q[i * n : (i + 1) * n, i * n : (i + 1) * n])[0] > 1 - 1e-6 for i in range(N))


@pytest.mark.parametrize("case", ["gb", "ga"])
def test_its_gains_verify(case):
    problem = paper_problem(case)
    outcome = design_factor_width(problem)
    assert outcome.verified and outcome.certificate == "factor_width"
    assert verify(problem, outcome.iterate.gains).passed
    assert "factor-width-two" in outcome.message
    # W = I: all neighbour coupling is carried by M, as in the block-diagonal design
    assert np.array_equal(outcome.iterate.gains.W, np.eye(problem.n_nodes))
    assert np.allclose(outcome.iterate.P, np.linalg.inv(outcome.iterate.Q))


def test_a_certified_rate_is_rechecked_from_the_gains():
    """Gains designed at rate 0.6 verify at it from the gains alone; what the solver's Q proves is recomputed."""
    problem = paper_problem("gb")
    outcome = design_factor_width(problem, rate=0.6)
    assert outcome.verified
    S, Q = error_matrix(problem, outcome.iterate.gains), outcome.iterate.Q
    rho = outcome.verification.spectral_radius
    assert rho < 0.6
    # The rate Q proves, recomputed as the certificate's rate_bound is: it bounds ρ(S), and SᵀQS ⪯ rate²Q holds
    # to within the engine's own bound on the rounding of Q − (S/rate)ᵀQ(S/rate).
    rate = certified_rate(S, Q)
    assert rate is not None and rho <= rate
    decrease, rounding = lyapunov_decrease(S / rate, Q)
    assert decrease >= -rounding
    # SᵀQS ⪯ 0.36·Q, the constraint posed, holds to the solver's accuracy
    assert np.linalg.eigvalsh(0.36 * Q - S.T @ Q @ S)[0] >= -SOLVER_ACCURACY * np.abs(Q).max()
    # the same gains are not certified at a rate below their ρ(S)
    below = verify(problem, outcome.iterate.gains, 0.9 * outcome.verification.spectral_radius)
    assert not below.passed and "claimed rate" in below.reasons[0]


def test_it_refuses_a_rate_it_cannot_certify():
    outcome = design_factor_width(paper_problem("gb"), rate=0.2)
    assert outcome.report.infeasible
    assert outcome.iterate is None and not outcome.verified
    assert "infeasible" in outcome.message and "factor-width-two" in outcome.message


def test_it_refuses_a_network_that_cannot_see_an_unstable_mode():
    A = np.diag([1.2, 0.5])
    problem = Problem.build(A, [[[0.0, 1.0]], [[0.0, 1.0]]], [("a", "b"), ("b", "a")], node_ids=["a", "b"])
    outcome = design_factor_width(problem)
    assert outcome.report.infeasible and not outcome.verified


def test_bisection_finds_a_smaller_rate_and_keeps_only_verified_ones():
    problem = paper_problem("gb")
    search = fastest_factor_width(problem, tolerance=0.05)
    assert search.rate is not None and search.rate < 1
    assert search.best.verified
    assert verify(problem, search.best.iterate.gains, search.rate).passed
    failed = [tried.rate for tried in search.tried if not tried.verified]
    assert failed and max(failed) < search.rate  # it did find the edge, from below
    assert search.rate - max(failed) < 0.05


def test_the_recovered_lyapunov_matrix_is_block_diagonal():
    problem = paper_problem("gb")
    point = solved(problem).iterate()
    n = problem.n_states
    blocks = [point.Q[i * n : (i + 1) * n, i * n : (i + 1) * n] for i in range(problem.n_nodes)]
    assert np.array_equal(point.Q, block_diag(*blocks))


def test_a_single_node_and_a_relay_node():
    alone = design_factor_width(Problem.build(np.array([[1.5]]), [[[1.0]]]))
    assert alone.verified and alone.verification.spectral_radius < 1
    A = np.array([[1.1, 0.2], [0.0, 0.7]])
    C = [[[1.0, 0.0]], np.zeros((0, 2)), [[0.0, 1.0]]]  # b measures nothing and only relays
    relay = Problem.build(A, C, [("a", "b"), ("b", "c"), ("c", "a")], node_ids=["a", "b", "c"])
    outcome = design_factor_width(relay)
    assert outcome.verified and outcome.iterate.gains.L[1].shape == (2, 0)


NOISY = DesignOptions(noise={"process": 0.1, "measurement": 0.1})


def exact_mse(problem: Problem, gains) -> float:
    covariance = steady_state_covariance(error_matrix(problem, gains), noise_covariance(problem, gains))
    return float(np.trace(covariance))


@pytest.mark.parametrize("rate", [None, 0.8])
def test_the_min_variance_program_certifies_an_mse_bound_that_the_gains_meet(rate):
    """Its pieces prove Q − SᵀQS ⪰ I (and SᵀQS ⪯ rate²Q), so tr(VQ) bounds the exact MSE of its own gains."""
    problem = paper_problem("gb").with_options(NOISY)
    program = BlockProgram(problem, "min_variance", cone="factor_width", rate=rate)
    report = program.solve()
    assert report.usable
    point = program.iterate()
    S, Q = error_matrix(problem, point.gains), point.Q
    decrease = np.linalg.eigvalsh(Q - S.T @ Q @ S)[0]
    assert decrease > 1 - 1e-3  # Q − SᵀQS ⪰ I, up to the solver's accuracy
    if rate is not None:
        assert np.linalg.eigvalsh(rate**2 * Q - S.T @ Q @ S)[0] > -SOLVER_ACCURACY * np.abs(Q).max()
    bound = float(np.trace(noise_covariance(problem, point.gains) @ Q)) / decrease
    assert bound == pytest.approx(report.objective, rel=1e-3)  # the solver's value is the bound, recomputed
    # the bound the engine claims divides by λ_min(Q − SᵀQS) less its rounding bound: the exact MSE never exceeds it
    claimed = mse_bound(problem, point.gains, Q)
    assert claimed is not None and exact_mse(problem, point.gains) <= claimed


def test_min_variance_on_the_factor_width_path_lowers_the_exact_mse():
    problem = paper_problem("gb").with_options(NOISY)
    plain = design_factor_width(problem)
    quiet = design_factor_width(problem, objective="min_variance")
    assert plain.verified and quiet.verified and quiet.program == "factor_width_min_variance"
    assert exact_mse(problem, quiet.iterate.gains) < exact_mse(problem, plain.iterate.gains)


def test_design_with_factor_width_and_min_variance_reports_a_rechecked_bound():
    problem = paper_problem("gb").with_options(
        DesignOptions(lyapunov="factor_width", objective="min_variance", noise=NOISY.noise)
    )
    result = design(problem)
    assert result.feasible and result.start == "factor_width" and result.certificate.lyapunov == "factor_width"
    assert [row.program for row in result.history] == ["factor_width_min_variance"]
    assert "min-variance SDP" in result.message
    total = sum(result.performance.steady_state_mse.values())
    assert total <= result.certificate.mse_bound
    assert result.certificate.mse_bound == pytest.approx(result.history[0].objective, rel=1e-3)


def test_without_a_min_variance_solution_the_factor_width_path_returns_the_feasibility_design_and_says_so(
    monkeypatch,
):
    """When the min-variance SDP gives nothing and no program comes after it, the feasibility design is returned."""
    # On G_a, Q spans 1 to 10⁸ and Clarabel has failed on the min-variance program; whether it does depends on the
    # release, so the failure is made certain here.
    solve = BlockProgram.solve

    def min_variance_fails(program: BlockProgram, *args, **kwargs) -> SolveReport:
        if program.goal == "min_variance":
            return SolveReport("error", None, 0.0, "made to fail")
        return solve(program, *args, **kwargs)

    monkeypatch.setattr(BlockProgram, "solve", min_variance_fails)
    options = DesignOptions(lyapunov="factor_width", objective="min_variance", noise=NOISY.noise)
    result = design(paper_problem("ga").with_options(options))
    assert [row.program for row in result.history] == ["factor_width_min_variance", "factor_width"]
    assert result.history[0].solver_status == "error"  # the failure made above, recorded as it came
    assert result.feasible and "as the min-variance program gave none (the solver failed" in result.message
    # its Q decreases by margin·I only, below the rounding of Q − SᵀQS: no bound is claimed, the exact MSE is given
    assert result.certificate.mse_bound is None and "mse_bound is null" in result.message
    assert all(value > 0 for value in result.performance.steady_state_mse.values())


def test_auto_takes_the_factor_width_path_for_every_objective_above_the_block_diagonal_limit():
    limits = DesignLimits(max_block_diagonal_stacked_states=20)  # G_b has N·n_x = 25
    programs = {"feasible": "factor_width", "fastest": "factor_width", "min_variance": "factor_width_min_variance"}
    for objective, program in programs.items():
        problem = paper_problem("gb").with_options(DesignOptions(objective=objective, noise=NOISY.noise))
        result = design(problem, limits=limits)
        assert result.feasible and result.certificate.lyapunov == "factor_width", objective
        assert {row.program for row in result.history} == {program}, objective


def test_the_bisection_reports_each_solve_as_it_ends_and_stops_when_asked():
    problem = paper_problem("gb")
    seen = []
    search = fastest_factor_width(problem, tolerance=0.05, on_solve=seen.append)
    assert seen == list(search.tried)
    stopped = fastest_factor_width(problem, on_solve=seen.append, should_stop=lambda: len(seen) > len(search.tried))
    assert len(stopped.tried) == 1
