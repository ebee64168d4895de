"""The block factor-width-two design: its certificate, its verification, what it refuses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import block_diag

from dse_engine import Problem, error_matrix, paper_problem, verify
from dse_engine.factor_width import (
    FactorWidthProgram,
    design_factor_width,
    fastest_factor_width,
)


def certificate_matrix(problem: Problem, Q: np.ndarray, S: np.ndarray, rate: float) -> np.ndarray:
    """𝕄 = [[rate²Q, (QS)ᵀ], [QS, Q]], the block-diagonal LMI's matrix, from numbers alone."""
    QS = Q @ S
    return np.block([[rate**2 * Q, QS.T], [QS, Q]])


def solved(problem: Problem, rate: float | None = None) -> FactorWidthProgram:
    program = FactorWidthProgram(problem, rate)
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
        assert np.linalg.eigvalsh((X + X.T) / 2)[0] > -1e-6 * np.abs(X).max()
        rows = np.r_[a * n : (a + 1) * n, b * n : (b + 1) * n]
        total[np.ix_(rows, rows)] += X
    scale = np.abs(M).max()
    assert np.abs(total - (M - problem.options.margin * np.eye(2 * N * n))).max() < 1e-6 * scale
    # hence the block-diagonal LMI holds with the same Q and gains
    assert np.linalg.eigvalsh((M + M.T) / 2)[0] > -1e-6 * scale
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
    problem = paper_problem("gb")
    outcome = design_factor_width(problem, rate=0.6)
    assert outcome.verified
    S = error_matrix(problem, outcome.iterate.gains)
    assert outcome.verification.spectral_radius < 0.6
    Q = outcome.iterate.Q
    assert np.linalg.eigvalsh(0.36 * Q - S.T @ Q @ S)[0] > 0  # SᵀQS ⪯ λ²Q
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
