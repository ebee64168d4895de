"""Consensus weights: W of each kind on the graph, and reweighting that leaves S (so the verification) as it was."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import DesignOptions, GainsError, Problem, ProblemError, design, error_matrix, paper_problem, verify
from dse_engine.model.document import parse_problem, problem_to_document
from dse_engine.model.gains import Gains
from dse_engine.model.weights import KINDS, consensus_weights, reweight


@pytest.fixture(scope="module")
def gb() -> tuple[Problem, Gains]:
    problem = paper_problem("gb")
    result = design(problem)
    assert result.feasible, result.message
    return problem, result.numeric_gains(problem)


def support(problem: Problem) -> np.ndarray:
    allowed = np.eye(problem.n_nodes, dtype=bool)
    for source, target in problem.edges:
        allowed[target, source] = True
    return allowed


@pytest.mark.parametrize("kind", KINDS)
def test_reweighting_keeps_S_and_the_verification(gb, kind) -> None:
    problem, gains = gb
    reweighted = reweight(problem, gains, kind)
    S, S_new = error_matrix(problem, gains), error_matrix(problem, reweighted)
    assert np.max(np.abs(S_new - S)) <= 1e-12 * np.max(np.abs(S))
    before, after = verify(problem, gains), verify(problem, reweighted)
    assert after.passed, after.reasons
    assert after.spectral_radius == pytest.approx(before.spectral_radius, rel=1e-9)
    assert_allclose(reweighted.W, consensus_weights(problem, kind), atol=1e-15)
    for old, new in zip(gains.L, reweighted.L, strict=True):
        assert np.array_equal(old, new)


@pytest.mark.parametrize("kind", KINDS)
def test_weights_sum_to_one_per_row_on_the_graphs_support(gb, kind) -> None:
    problem, _ = gb
    W = consensus_weights(problem, kind)
    assert_allclose(W.sum(axis=1), 1.0, atol=1e-15)
    assert np.all(W >= 0)
    allowed = support(problem)
    assert not np.any(W[~allowed])
    expected = np.eye(problem.n_nodes, dtype=bool) if kind == "identity" else allowed
    assert np.array_equal(W != 0, expected)


def test_weights_of_gb_worked_by_hand(gb) -> None:
    # G_b: 1→2, 2→3, 3→4, 2→4, 4→5, 5→1. In-degrees d = (1, 1, 1, 2, 1); node 4 hears 3 and 2.
    problem, _ = gb
    uniform, metropolis = consensus_weights(problem, "uniform"), consensus_weights(problem, "metropolis")
    node = {node_id: k for k, node_id in enumerate(problem.node_ids)}

    def w(W, i, j):
        return W[node[i], node[j]]

    assert (w(uniform, "4", "4"), w(uniform, "4", "3"), w(uniform, "4", "2")) == pytest.approx((1 / 3,) * 3)
    assert (w(uniform, "1", "1"), w(uniform, "1", "5")) == pytest.approx((1 / 2, 1 / 2))
    # ϖ_54 = 1/(1 + max(d_5, d_4)) = 1/3, so ϖ_55 = 2/3; ϖ_32 = 1/(1 + max(1, 1)) = 1/2.
    assert (w(metropolis, "5", "4"), w(metropolis, "5", "5")) == pytest.approx((1 / 3, 2 / 3))
    assert (w(metropolis, "3", "2"), w(metropolis, "3", "3")) == pytest.approx((1 / 2, 1 / 2))
    assert (w(metropolis, "4", "2"), w(metropolis, "4", "3"), w(metropolis, "4", "4")) == pytest.approx((1 / 3,) * 3)


def test_metropolis_weights_of_a_symmetric_graph_are_symmetric_and_doubly_stochastic() -> None:
    # A path 1 – 2 – 3 – 4 with a spur 2 – 5, every edge both ways: degrees (1, 3, 2, 1, 1).
    pairs = [("1", "2"), ("2", "3"), ("3", "4"), ("2", "5")]
    edges = pairs + [(t, s) for s, t in pairs]
    problem = Problem.build([[0.5]], [[[1.0]]] * 5, edges)
    W = consensus_weights(problem, "metropolis")
    assert_allclose(W, W.T, atol=1e-15)
    assert_allclose(W.sum(axis=0), 1.0, atol=1e-15)
    assert W[0, 1] == pytest.approx(1 / 4) and W[0, 0] == pytest.approx(3 / 4)


def test_reweighting_there_and_back_restores_the_gains(gb) -> None:
    problem, gains = gb
    back = reweight(problem, reweight(problem, gains, "metropolis"), "identity")
    assert_allclose(back.W, gains.W, atol=1e-15)
    for old, new in zip(gains.M, back.M, strict=True):
        assert_allclose(new, old, rtol=0, atol=1e-12 * np.max(np.abs(old)))


def test_row_sums_off_one_are_kept_so_that_S_is(gb) -> None:
    # A W from an SDP meets Σ_j ϖ_ij = 1 only to the solver's tolerance.
    problem, gains = gb
    W = gains.W + np.diag([1e-9, -2e-9, 0.0, 0.0, 3e-9])
    off = Gains(W=W, L=gains.L, M=gains.M)
    reweighted = reweight(problem, off, "uniform")
    assert_allclose(reweighted.W.sum(axis=1), W.sum(axis=1), rtol=0, atol=1e-15)
    S = error_matrix(problem, off)
    assert np.max(np.abs(error_matrix(problem, reweighted) - S)) <= 1e-12 * np.max(np.abs(S))


def test_a_W_off_the_graph_cannot_be_reweighted(gb) -> None:
    problem, gains = gb
    W = gains.W.copy()
    W[0, 2] = 0.1  # node 1 does not hear node 3
    with pytest.raises(GainsError, match=r"no edge '3' → '1'"):
        reweight(problem, Gains(W=W, L=gains.L, M=gains.M), "uniform")


def test_the_option_defaults_to_identity_and_names_an_unknown_kind() -> None:
    assert DesignOptions().weights == "identity"
    document = problem_to_document(paper_problem("gb"))
    assert parse_problem({**document, "options": {"weights": "metropolis"}}).options.weights == "metropolis"
    with pytest.raises(ProblemError) as raised:
        parse_problem({**document, "options": {"weights": "average"}})
    assert [error.field for error in raised.value.errors] == ["options.weights"]
    with pytest.raises(ValueError, match="one of identity, uniform, metropolis"):
        consensus_weights(paper_problem("gb"), "average")  # type: ignore[arg-type]
