"""The error matrix S = W⊗A + LC − M̄ and the independent check of a design.

The property tests build gains whose verdict is known from the mathematics:
an unstable mode that no node sees stays an eigenvalue of S whatever the gains,
and fully measured nodes can be given gains with S = diag(K_i), ‖K_i‖₂ < 1.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from scipy.linalg import block_diag

from dse_engine import Gains, GainsError, Problem, error_matrix, paper_problem, verify
from dse_engine.checks.verification import lyapunov_certificate

seeds = st.integers(0, 2**32 - 1)
state_counts = st.integers(1, 3)


@st.composite
def networks(draw: st.DrawFn, max_nodes: int = 4) -> tuple[int, list[tuple[int, int]]]:
    """A node count and any set of directed edges between distinct nodes."""
    n_nodes = draw(st.integers(1, max_nodes))
    pairs = [(s, t) for s in range(n_nodes) for t in range(n_nodes) if s != t]
    keep = draw(st.lists(st.booleans(), min_size=len(pairs), max_size=len(pairs)))
    return n_nodes, [pair for pair, kept in zip(pairs, keep, strict=True) if kept]


def build(A: np.ndarray, C: list[np.ndarray], edges: list[tuple[int, int]]) -> Problem:
    """A problem whose node ids are "1".."N", with edges given by node index."""
    return Problem.build(A, C, [(str(s + 1), str(t + 1)) for s, t in edges])


def random_weights(rng: np.random.Generator, n_nodes: int, edges: list[tuple[int, int]]) -> np.ndarray:
    """W with ϖ_ij ≠ 0 only on the graph's edges j → i and the diagonal, rows summing to 1."""
    W = np.zeros((n_nodes, n_nodes))
    for source, target in edges:
        W[target, source] = rng.standard_normal()
    W[np.diag_indices(n_nodes)] = 1.0 - W.sum(axis=1)
    return W


def stein_series(S: np.ndarray, terms: int) -> np.ndarray:
    """X = Σ_k (Sᵀ)^k S^k, the solution of SᵀXS − X = −I when ρ(S) < 1."""
    X = np.zeros_like(S)
    power = np.eye(S.shape[0])
    for _ in range(terms):
        X += power.T @ power
        power = S @ power
    return X


def error_step_node_by_node(problem: Problem, gains: Gains, e: np.ndarray) -> np.ndarray:
    """One step of the paper's per-node error recursion (proof of Theorem 1)."""
    n = problem.n_states
    blocks = e.reshape(problem.n_nodes, n)
    following = np.zeros_like(blocks)
    for i in range(problem.n_nodes):
        consensus = gains.W[i, i] * blocks[i]
        coupling = np.zeros(n)
        for k, (j, target) in enumerate(problem.edges):
            if target == i:
                consensus += gains.W[i, j] * blocks[j]
                coupling += gains.M[k] @ (blocks[i] - blocks[j])
        following[i] = problem.A @ consensus + gains.L[i] @ problem.C[i] @ blocks[i] - coupling
    return following.reshape(-1)


# --- error_matrix --------------------------------------------------------------------


def test_error_matrix_of_a_two_node_chain_by_hand():
    # Edge 1 → 2, A = [[1, 2], [3, 4]], C_1 = [1 0], C_2 = [0 1], ϖ_21 = 0.25, ϖ_22 = 0.75.
    # e_1' = (A + L_1 C_1) e_1                        = [[6, 2], [9, 4]] e_1
    # e_2' = (ϖ_21 A + M_21) e_1                      = [[1.25, 0.5], [0.75, 3]] e_1
    #      + (ϖ_22 A + L_2 C_2 − M_21) e_2            + [[−0.25, 8.5], [2.25, 9]] e_2
    problem = Problem.build([[1.0, 2.0], [3.0, 4.0]], [[[1.0, 0.0]], [[0.0, 1.0]]], [("1", "2")])
    gains = Gains(
        W=np.array([[1.0, 0.0], [0.25, 0.75]]),
        L=(np.array([[5.0], [6.0]]), np.array([[7.0], [8.0]])),
        M=(np.array([[1.0, 0.0], [0.0, 2.0]]),),
    )
    expected = np.array(
        [
            [6.0, 2.0, 0.0, 0.0],
            [9.0, 4.0, 0.0, 0.0],
            [1.25, 0.5, -0.25, 8.5],
            [0.75, 3.0, 2.25, 9.0],
        ]
    )
    assert_allclose(error_matrix(problem, gains), expected, rtol=0, atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(network=networks(), n_states=state_counts, seed=seeds)
def test_error_matrix_matches_the_node_by_node_recursion(network, n_states, seed):
    n_nodes, edges = network
    rng = np.random.default_rng(seed)
    C = [rng.standard_normal((rng.integers(0, 3), n_states)) for _ in range(n_nodes)]
    problem = build(rng.standard_normal((n_states, n_states)), C, edges)
    gains = Gains(
        W=random_weights(rng, n_nodes, edges),
        L=tuple(rng.standard_normal((n_states, c.shape[0])) for c in problem.C),
        M=tuple(rng.standard_normal((n_states, n_states)) for _ in problem.edges),
    )
    e = rng.standard_normal(n_nodes * n_states)
    by_nodes = error_step_node_by_node(problem, gains, e)
    assert_allclose(error_matrix(problem, gains) @ e, by_nodes, atol=1e-12)


# --- verify rejects non-convergent gains ---------------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    network=networks(),
    n_states=state_counts,
    magnitude=st.floats(1.01, 4.0),
    negative=st.booleans(),
    seed=seeds,
)
@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")  # Stein equation near λ_iλ_j = 1
def test_unstable_mode_hidden_from_every_node_is_rejected(network, n_states, magnitude, negative, seed):
    # A e_0 = λ e_0 with |λ| ≥ 1 and C_i e_0 = 0 at every node. For e = 1_N ⊗ e_0:
    # (W⊗A) e = (W 1) ⊗ λe_0 = λe, LC e = 0, M̄ e = 0 (each block row of M̄ sums to zero),
    # so S e = λ e for every W with W 1 = 1 and every L and M: ρ(S) ≥ |λ| > 1.
    # (|λ| = 1 exactly is test_unit_eigenvalue_is_rejected_when_rounding_puts_it_inside.)
    n_nodes, edges = network
    rng = np.random.default_rng(seed)
    eigenvalue = -magnitude if negative else magnitude
    A = rng.standard_normal((n_states, n_states))
    A[:, 0] = 0.0
    A[0, 0] = eigenvalue
    C = []
    for _ in range(n_nodes):
        c = rng.standard_normal((rng.integers(0, 3), n_states))
        c[:, 0] = 0.0
        C.append(c)
    problem = build(A, C, edges)
    gains = Gains(
        W=random_weights(rng, n_nodes, edges),
        L=tuple(rng.standard_normal((n_states, c.shape[0])) for c in problem.C),
        M=tuple(rng.standard_normal((n_states, n_states)) for _ in problem.edges),
    )
    e = np.tile(np.eye(n_states)[0], n_nodes)
    S = error_matrix(problem, gains)
    assert_allclose(S @ e, eigenvalue * e, atol=1e-12 * (1 + np.linalg.norm(S)))

    verification = verify(problem, gains)
    assert verification.passed is False
    assert verification.structure_ok
    assert verification.spectral_radius >= magnitude * (1 - 1e-9)
    assert any(reason.startswith("ρ(S) = ") for reason in verification.reasons)


def test_spectral_radius_exactly_one_is_rejected():
    # W = I, L = 0, M = 0 gives S = I⊗A = I for A = [[1]]: the error neither grows nor decays,
    # and λ_i λ_j = 1 makes the Stein equation singular.
    problem = Problem.build([[1.0]], [[[1.0]], [[1.0]]], [("1", "2"), ("2", "1")])
    gains = Gains(W=np.eye(2), L=(np.zeros((1, 1)),) * 2, M=(np.zeros((1, 1)),) * 2)
    verification = verify(problem, gains)
    assert verification.passed is False
    assert verification.spectral_radius == 1.0
    assert verification.lyapunov_min_eigenvalue is None
    assert any(reason.startswith("ρ(S) = 1 ≥ 1") for reason in verification.reasons)
    assert any("no usable solution" in reason for reason in verification.reasons)


@pytest.mark.filterwarnings("ignore::scipy.linalg.LinAlgWarning")
def test_unit_eigenvalue_is_rejected_when_rounding_puts_it_inside():
    # A = [[1]] seen by no node, edges 1 ⇄ 2, L = 0, W = [[0.9, 0.1], [0.1, 0.9]],
    # M_12 = 0.4, M_21 = 0.5: S = [[0.9 − 0.4, 0.1 + 0.4], [0.1 + 0.5, 0.9 − 0.5]]
    # = [[0.5, 0.5], [0.6, 0.4]]. Its rows sum to 1, so S 1 = 1: the consensus error never
    # decays (the other eigenvalue is trace − 1 = −0.1).
    problem = Problem.build([[1.0]], [[[0.0]], [[0.0]]], [("1", "2"), ("2", "1")])
    gains = Gains(
        W=np.array([[0.9, 0.1], [0.1, 0.9]]),
        L=(np.zeros((1, 1)), np.zeros((1, 1))),
        M=(np.array([[0.5]]), np.array([[0.4]])),
    )
    S = error_matrix(problem, gains)
    assert_allclose(S, [[0.5, 0.5], [0.6, 0.4]], atol=1e-15)
    assert_allclose(S @ np.ones(2), np.ones(2), atol=1e-15)
    assert verify(problem, gains).passed is False


def test_solvable_stein_equation_with_unstable_S_is_not_a_certificate():
    # S = [[2]]: 4X − X = −1 gives X = −1/3, which is not positive definite.
    problem = Problem.build([[2.0]], [[[1.0]]])
    verification = verify(problem, Gains(W=np.eye(1), L=(np.zeros((1, 1)),), M=()))
    assert verification.passed is False
    assert_allclose(verification.lyapunov_min_eigenvalue, -1 / 3, rtol=1e-12)
    assert any("not positive definite" in reason for reason in verification.reasons)


# --- verify accepts convergent gains -------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(network=networks(), n_states=state_counts, contraction=st.floats(0.0, 0.9), seed=seeds)
def test_constructed_convergent_gains_are_accepted(network, n_states, contraction, seed):
    # Every node measures the whole state (C_i = I). With M_ij = −ϖ_ij A the off-diagonal
    # blocks ϖ_ij A + M_ij vanish, and with L_i = K_i − A the diagonal blocks are
    # ϖ_ii A + K_i − A − Σ_j M_ij = K_i (rows of W sum to 1). So S = diag(K_i), and
    # ‖K_i‖₂ ≤ 0.9 gives ρ(S) ≤ 0.9 for any W on the graph's support.
    n_nodes, edges = network
    rng = np.random.default_rng(seed)
    A = 3.0 * rng.standard_normal((n_states, n_states))
    problem = build(A, [np.eye(n_states)] * n_nodes, edges)
    W = random_weights(rng, n_nodes, edges)
    K = []
    for _ in range(n_nodes):
        k = rng.standard_normal((n_states, n_states))
        K.append(contraction * rng.uniform() * k / np.linalg.norm(k, 2))
    gains = Gains(
        W=W,
        L=tuple(k - A for k in K),
        M=tuple(-W[target, source] * A for source, target in problem.edges),
    )
    S = error_matrix(problem, gains)
    assert_allclose(S, block_diag(*K), atol=1e-12 * (1 + np.abs(A).max() * n_nodes))

    verification = verify(problem, gains)
    assert verification.passed, verification.reasons
    assert verification.reasons == ()
    assert verification.structure_ok
    assert verification.spectral_radius <= contraction + 1e-9
    # X = I + SᵀXS ⪰ I, so its smallest eigenvalue is at least 1.
    assert verification.lyapunov_min_eigenvalue >= 1 - 1e-9
    # X − SᵀXS = I exactly; computed, it must be resolved well above its rounding bound.
    assert_allclose(verification.lyapunov_decrease, 1.0, rtol=1e-9)
    assert verification.lyapunov_rounding_bound < 1e-6

    X = lyapunov_certificate(S)
    identity = np.eye(S.shape[0])
    assert_allclose(S.T @ X @ S - X, -identity, atol=1e-9 * np.linalg.norm(X))
    # ‖S^k‖₂ ≤ 0.9^k, so 400 terms of the series leave a tail below 0.81^400 ≈ 1e-37.
    assert_allclose(X, stein_series(S, 400), atol=1e-9 * np.linalg.norm(X))
    assert_allclose(np.linalg.eigvalsh(X)[0], verification.lyapunov_min_eigenvalue, rtol=1e-9)


def test_paper_ring_admits_deadbeat_gains():
    # On G_a, node i measures x_i (A is diagonal, a_i = A_ii). Take W = I, L_i = −a_i e_i and,
    # for the ring edge j → i, M_ij = A − a_i e_i e_iᵀ. Then coordinate i of e_i becomes
    # a_i e_i,i − a_i e_i,i = 0, and coordinate k ≠ i of e_i becomes
    # a_k e_i,k − a_k (e_i,k − e_j,k) = a_k e_j,k: each mode is zeroed at the node that
    # measures it and that zero travels round the ring, so S⁵ = 0. An observer of
    # eq. (observer) thus exists on G_a (where the paper reports that Algorithm 1 finds
    # none), and verify must accept it.
    problem = paper_problem("ga")
    n = problem.n_states
    a = np.diag(problem.A)
    unit = np.eye(n)
    gains = Gains(
        W=np.eye(problem.n_nodes),
        L=tuple(-a[i] * unit[:, [i]] for i in range(problem.n_nodes)),
        M=tuple(problem.A - a[i] * np.outer(unit[i], unit[i]) for _, i in problem.edges),
    )
    S = error_matrix(problem, gains)
    assert_array_equal(np.linalg.matrix_power(S, 5), 0.0)
    assert np.abs(np.linalg.matrix_power(S, 4)).max() > 0
    verification = verify(problem, gains)
    assert verification.passed, verification.reasons
    assert verification.spectral_radius < 1e-6


# --- verify checks the structure of W ------------------------------------------------
# A = 0 makes W⊗A vanish, so S = LC − M̄ is stable and only the structure check can object.


def test_rows_of_W_must_sum_to_one():
    problem = Problem.build([[0.0]], [[[1.0]]])
    verification = verify(problem, Gains(W=np.array([[0.9]]), L=(np.array([[0.5]]),), M=()))
    assert verification.spectral_radius == 0.5
    assert verification.passed is False
    assert verification.structure_ok is False
    assert_allclose(verification.max_row_sum_error, 0.1, rtol=1e-12)
    assert verification.reasons == ("rows of W must sum to 1; the largest deviation is 0.1",)


def test_row_sums_within_rounding_are_accepted():
    problem = Problem.build([[0.0]], [[[1.0]]])
    gains = Gains(W=np.array([[1.0 + 1e-12]]), L=(np.array([[0.5]]),), M=())
    verification = verify(problem, gains)
    assert verification.passed, verification.reasons


def test_weight_off_the_graph_is_rejected():
    # Edge 1 → 2 only, so ϖ_12 (node 1 listening to node 2) must be zero.
    problem = Problem.build([[0.0]], [[[1.0]], [[1.0]]], [("1", "2")])
    gains = Gains(
        W=np.array([[0.5, 0.5], [0.5, 0.5]]),
        L=(np.array([[0.5]]), np.array([[0.5]])),
        M=(np.zeros((1, 1)),),
    )
    verification = verify(problem, gains)
    assert verification.spectral_radius < 1
    assert verification.passed is False
    assert verification.structure_ok is False
    assert verification.reasons == ("W[0][1] = 0.5 but there is no edge '2' → '1'",)


def test_verification_dictionary_is_JSON():
    problem = Problem.build([[0.0]], [[[1.0]]])
    data = verify(problem, Gains(W=np.eye(1), L=(np.array([[0.5]]),), M=())).to_dict()
    assert json.loads(json.dumps(data))["passed"] is True
    assert data["reasons"] == []


# --- gains documents -----------------------------------------------------------------


def chain_with_relay() -> Problem:
    """Three 2-state nodes on 1 → 2 → 3 → 1 plus 1 → 3; node 2 is a relay without sensor."""
    C = [[[1.0, 0.0]], [], [[0.0, 1.0], [1.0, 1.0]]]
    edges = [("1", "2"), ("2", "3"), ("3", "1"), ("1", "3")]
    return Problem.build([[1.0, 1.0], [0.0, 2.0]], C, edges)


def random_gains(problem: Problem, seed: int) -> Gains:
    rng = np.random.default_rng(seed)
    edges = list(problem.edges)
    n = problem.n_states
    return Gains(
        W=random_weights(rng, problem.n_nodes, edges),
        L=tuple(rng.standard_normal((n, c.shape[0])) for c in problem.C),
        M=tuple(rng.standard_normal((n, n)) for _ in edges),
    )


def test_gains_document_round_trips_through_JSON():
    problem = chain_with_relay()
    gains = random_gains(problem, seed=3)
    document = json.loads(json.dumps(gains.to_document(problem).model_dump()))
    assert document["node_ids"] == ["1", "2", "3"]
    assert [(m["source"], m["target"]) for m in document["M"]] == [
        ("1", "2"),
        ("2", "3"),
        ("3", "1"),
        ("1", "3"),
    ]
    copy = Gains.from_document(document, problem)
    assert_array_equal(copy.W, gains.W)
    for mine, theirs in zip((*copy.L, *copy.M), (*gains.L, *gains.M), strict=True):
        assert mine.shape == theirs.shape
        assert_array_equal(mine, theirs)
    assert_array_equal(error_matrix(problem, copy), error_matrix(problem, gains))


def test_relay_node_needs_no_L_in_the_document():
    problem = chain_with_relay()
    document = random_gains(problem, seed=4).to_document(problem).model_dump()
    del document["L"]["2"]
    assert Gains.from_document(document, problem).L[1].shape == (2, 0)


def test_M_entries_may_come_in_any_order():
    problem = chain_with_relay()
    gains = random_gains(problem, seed=5)
    document = gains.to_document(problem).model_dump()
    document["M"].reverse()
    assert_array_equal(Gains.from_document(document, problem).M[0], gains.M[0])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(node_ids=["3", "2", "1"]), "gains.node_ids ['3', '2', '1'] differ"),
        (lambda d: d["L"].pop("3"), "gains.L has no gain for node '3'"),
        (lambda d: d["L"].update({"1": [[1.0]]}), "gains.L['1'] has 1 row, expected 2"),
        (lambda d: d["L"].update({"3": [[1.0], [2.0]]}), "gains.L['3'] has 1 column but node '3'"),
        (lambda d: d["M"].pop(1), "gains.M has no gain for edge '2' → '3'"),
        (lambda d: d["M"][0].update(M=[[1.0, 2.0]]), "gains.M['1'→'2'] has 1 row, expected 2"),
        (lambda d: d.update(W=[[1.0, 0.0], [0.0, 1.0]]), "gains.W has 2 rows, expected 3"),
        (lambda d: d.update(W=[[1.0, 0.0, "x"]] * 3), "gains.W[0][2]"),
    ],
    ids=["node order", "missing L", "L rows", "L cols", "missing M", "M rows", "W cols", "W type"],
)
def test_gains_document_that_does_not_fit_is_rejected(change, message):
    problem = chain_with_relay()
    document = random_gains(problem, seed=6).to_document(problem).model_dump()
    change(document)
    with pytest.raises(GainsError, match=re.escape(message)):
        Gains.from_document(document, problem)


def test_gain_for_an_edge_the_graph_lacks_is_rejected():
    problem = chain_with_relay()
    document = random_gains(problem, seed=7).to_document(problem).model_dump()
    document["M"].append({"source": "2", "target": "1", "M": [[1.0, 0.0], [0.0, 1.0]]})
    with pytest.raises(GainsError, match="'2' → '1'"):
        Gains.from_document(document, problem)


@pytest.mark.parametrize("missing", ["W", "L"])
def test_empty_gain_for_a_node_with_outputs_is_rejected(missing):
    problem = chain_with_relay()
    document = random_gains(problem, seed=8).to_document(problem).model_dump()
    if missing == "W":
        del document["W"]
    else:
        document["L"]["1"] = []
    with pytest.raises(GainsError):
        Gains.from_document(document, problem)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_blocked_stein_solver_agrees_with_scipy(monkeypatch, seed):
    """Random S with complex pairs, small blocks so that the recursion cuts between 2×2 Schur blocks."""
    from scipy.linalg import solve_discrete_lyapunov

    from dse_engine.checks import stein

    monkeypatch.setattr(stein, "BLOCK", 7)
    rng = np.random.default_rng(seed)
    S = rng.standard_normal((90, 90))
    S *= 0.95 / np.max(np.abs(np.linalg.eigvals(S)))
    Q = np.eye(90) + 0.1 * (lambda R: R @ R.T)(rng.standard_normal((90, 90)))
    X = stein.solve_stein(S, Q)
    assert np.abs(S.T @ X @ S - X + Q).max() < 1e-10 * np.abs(X).max()
    assert_allclose(X, solve_discrete_lyapunov(S.T, Q), rtol=0, atol=1e-10 * np.abs(X).max())


def test_the_blocked_stein_solver_declines_an_eigenvalue_at_minus_one():
    from dse_engine.checks.stein import solve_stein

    S = np.diag([-1.0, 0.5, 0.2])
    assert solve_stein(S, np.eye(3)) is None


def test_verify_gives_the_same_verdict_with_the_blocked_stein_solver(monkeypatch, paper_designs):
    from dse_engine.checks import evaluation

    problem, result = paper_designs("gb")
    reference = verify(problem, result.gains)
    monkeypatch.setattr(evaluation, "BLOCKED_STEIN_STATES", 1)
    blocked = verify(problem, result.gains)
    assert blocked.passed == reference.passed
    assert_allclose(blocked.lyapunov_decrease, reference.lyapunov_decrease, rtol=1e-6)
    assert_allclose(blocked.lyapunov_rounding_bound, reference.lyapunov_rounding_bound, rtol=1e-9)


def count_calls(monkeypatch, function, key) -> dict[bytes, int]:
    """Replace ``function`` wherever a dse_engine module bound it by a wrapper counting its calls by
    ``key(args, result)``: a count, not a mock, for the function still computes."""
    import sys

    counts: dict[bytes, int] = {}

    def counting(*args, **kwargs):
        result = function(*args, **kwargs)
        counts[key(args, result)] = counts.get(key(args, result), 0) + 1
        return result

    for name, module in list(sys.modules.items()):
        if name.startswith("dse_engine") and module is not None and module.__dict__.get(function.__name__) is function:
            monkeypatch.setattr(module, function.__name__, counting)
    return counts


NOISE = {"process": 0.01, "measurement": 0.1}


@pytest.mark.parametrize(
    "options",
    [
        {},  # Algorithm 1 from the block-diagonal start, which is already complementary
        {"objective": "fastest"},  # rate programs, bisection, then the ρ(S) polish
        {"objective": "min_variance", "noise": NOISE},
        {"lyapunov": "factor_width"},  # the scalable rung: verified inside the factor-width design
        {"lyapunov": "factor_width", "objective": "fastest"},  # verified at each λ, then at plain stability
    ],
    ids=["default", "fastest", "min_variance", "factor_width", "factor_width_fastest"],
)
def test_a_design_verifies_its_final_gains_once(monkeypatch, options):
    """Each set of gains gets one Stein solve; the final gains' S and ρ(S) are built once and the
    certificate, the performance figures and the history reuse them."""
    from dse_engine import DesignOptions, design
    from dse_engine.checks import verification
    from dse_engine.model import gains

    problem = paper_problem("gb")
    stein = count_calls(monkeypatch, verification.lyapunov_certificate, lambda args, _: args[0].tobytes())
    radius = count_calls(monkeypatch, verification.spectral_radius, lambda args, _: args[0].tobytes())
    built = count_calls(monkeypatch, gains.error_matrix, lambda _, S: S.tobytes())
    result = design(problem, DesignOptions(**options))
    assert result.feasible
    final = error_matrix(problem, result.numeric_gains(problem)).tobytes()
    assert stein[final] == 1
    assert max(stein.values()) == 1  # no matrix's Stein equation solved twice: no gains verified twice
    assert result.performance.spectral_radius == result.verification.spectral_radius
    if options.get("objective") != "fastest" or "lyapunov" in options:  # the polish evaluates ρ(S) itself
        assert radius[final] == 1
        assert built[final] == 1
        assert result.verification.spectral_radius in [row.spectral_radius for row in result.history]
