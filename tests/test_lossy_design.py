"""Designs for lossy links (options.link_loss): mean-square stable at the loss asked for, checked exactly.

Every claim is checked against an independent computation written here: the dense second-moment map
S̄ ⊗ S̄ + Σ_k p_k(1 − p_k) G_k ⊗ G_k built from W, L and M by the observer's equations.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dse_engine import ProblemError, design, paper_document, paper_problem, parse_problem, plan, refusals
from dse_engine.checks.loss import loss_floor, loss_margin
from dse_engine.model.options import DesignOptions, NoiseSpec
from dse_engine.model.problem import Problem
from dse_engine.studies.changes import EdgeChange, apply_change
from dse_engine.studies.study import screen
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.run import DesignRun
from dse_engine.synthesis.solver import Iterate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import lossy_ring_problem

NOISE = NoiseSpec(process=1.0, measurement=0.1)


def modal_ring() -> Problem:
    """λ = 2 seen by node 1 only, on a bidirectional 3-ring: the loss floor is 2^(−2/2) = 0.5."""
    A = np.diag([2.0, 0.5])
    C = [np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([[0.0, 1.0]])]
    edges = [("1", "2"), ("2", "3"), ("3", "1"), ("2", "1"), ("3", "2"), ("1", "3")]
    return Problem.build(A, C, edges, node_ids=["1", "2", "3"])


def error_and_losses(problem: Problem, result) -> tuple[np.ndarray, list[np.ndarray]]:
    """S and the G_k from the returned W, L, M by eq. (observer): S_ii = ϖ_iiA + L_iC_i − Σ_j M_ij,
    S_ij = ϖ_ijA + M_ij; losing j → i makes node i use e_i for e_j (G_k moves S_ij onto S_ii)."""
    gains = result.gains.to_gains(problem)
    n, N = problem.n_states, problem.n_nodes
    S = np.zeros((N * n, N * n))
    for i in range(N):
        S[i * n : (i + 1) * n, i * n : (i + 1) * n] = gains.W[i, i] * problem.A + gains.L[i] @ problem.C[i]
    for (j, i), M in zip(problem.edges, gains.M, strict=True):
        S[i * n : (i + 1) * n, i * n : (i + 1) * n] -= M
        S[i * n : (i + 1) * n, j * n : (j + 1) * n] = gains.W[i, j] * problem.A + M
    changes = []
    for j, i in problem.edges:
        G = np.zeros_like(S)
        K = S[i * n : (i + 1) * n, j * n : (j + 1) * n]
        G[i * n : (i + 1) * n, i * n : (i + 1) * n] = K
        G[i * n : (i + 1) * n, j * n : (j + 1) * n] = -K
        changes.append(G)
    return S, changes


def dense_map(S: np.ndarray, changes: list[np.ndarray], p: float) -> np.ndarray:
    mean = S + p * sum(changes)
    return np.kron(mean, mean) + p * (1 - p) * sum(np.kron(G, G) for G in changes)


def radius(T: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(T))))


@pytest.mark.parametrize("nodes", [3, 4, 5, 6])
def test_ring_plants_whose_default_design_tolerates_little_loss_are_designed_stable_at_0_6(nodes):
    problem = lossy_ring_problem(nodes)
    default = design(problem)
    assert default.outcome == "feasible"
    margin = loss_margin(problem, default.gains.to_gains(problem)).value
    assert 0.08 <= margin <= 0.27, margin  # the cases: default designs tolerating 8–27 % loss

    lossy = design(problem, DesignOptions(link_loss=0.6))
    assert lossy.outcome == "feasible", lossy.message
    S, changes = error_and_losses(problem, lossy)
    exact = radius(dense_map(S, changes, 0.6))
    assert exact < 1  # mean-square stable at 0.6, by the independent dense map
    assert radius(S) < 1  # and stable when no message is lost
    assert lossy.performance.mean_square_spectral_radius == pytest.approx(exact, rel=1e-6)
    assert lossy.performance.loss_margin > 0.6
    # The certificate's mean-square rate, re-checked from Q, bounds the exact decay: ρ(T_p) ≤ λ².
    rate = lossy.certificate.mean_square_rate
    assert rate is not None and exact <= rate**2 * (1 + 1e-9)


def test_the_loss_floor_of_g_b_is_one_percent_and_a_design_above_it_is_refused_with_the_reason():
    """At or above the floor no gains are mean-square stable (a proof, dse_engine.checks.loss): refused before any
    SDP, naming the floor, the node and the mode; just below it the design runs."""
    problem = paper_problem("gb")
    assert loss_floor(problem) == pytest.approx(0.01, rel=1e-9)
    for link_loss in (0.02, 0.05, {"5->1": 0.5}):  # node 1's one in-edge is 5 → 1
        with pytest.raises(ProblemError) as refused:
            design(problem, DesignOptions(link_loss=link_loss))
        (error,) = refused.value.errors
        assert error.field == "options.link_loss"
        assert "loss floor of this plant and graph is 0.01" in error.message and "node '1'" in error.message
        assert "no gains of this observer are mean-square stable" in error.message
    assert refusals(problem.with_options(DesignOptions(link_loss=0.0099))) == []
    # node 4 receives from 3 and from 2: with 2 → 4 losing nothing it is never cut off
    assert refusals(problem.with_options(DesignOptions(link_loss={"3->4": 0.5}))) == []


def test_above_the_loss_floor_every_objective_is_refused():
    problem = modal_ring()
    assert loss_floor(problem) == pytest.approx(0.5)
    for objective in ("feasible", "fastest", "min_variance"):
        with pytest.raises(ProblemError) as refused:
            plan(problem, DesignOptions(link_loss=0.6, objective=objective, noise=NOISE))
        assert [error.field for error in refused.value.errors] == ["options.link_loss"], objective


def test_a_study_candidate_above_the_loss_floor_is_answered_without_a_design():
    problem = paper_problem("gb").with_options(DesignOptions(link_loss=0.02))
    change = EdgeChange(kind="add_edge", source="1", target="3")
    answer = screen(apply_change(problem, change), change)
    assert answer is not None and answer.outcome == "not_found" and "loss floor" in answer.message
    assert screen(paper_problem("gb").with_options(DesignOptions(link_loss=0.005)), change) is None


def test_below_the_loss_floor_the_modal_ring_is_designed_mean_square_stable():
    """The floor is necessary, not sufficient: here the block-diagonal certificate holds at 0.2 (not at 0.3)."""
    problem = modal_ring()
    result = design(problem, DesignOptions(link_loss=0.2))
    assert result.outcome == "feasible", result.message
    S, changes = error_and_losses(problem, result)
    assert radius(dense_map(S, changes, 0.2)) < 1 and radius(S) < 1


def test_the_lossy_min_variance_bound_is_above_the_exact_lossy_mse():
    problem = lossy_ring_problem(3)
    result = design(problem, DesignOptions(link_loss=0.6, objective="min_variance", noise=NOISE))
    assert result.outcome == "feasible", result.message
    S, changes = error_and_losses(problem, result)
    d = S.shape[0]
    gains = result.gains.to_gains(problem)
    n, N = problem.n_states, problem.n_nodes
    # The noise driving e: w enters every block, v_i through L_i.
    V = np.kron(np.ones((N, N)), np.eye(n))
    for i, L in enumerate(gains.L):
        V[i * n : (i + 1) * n, i * n : (i + 1) * n] += 0.1 * L @ L.T
    sigma = np.linalg.solve(np.eye(d * d) - dense_map(S, changes, 0.6), V.ravel()).reshape(d, d)
    exact = float(np.trace(sigma))
    assert sum(result.performance.lossy_steady_state_mse.values()) == pytest.approx(exact, rel=1e-6)
    bound = result.certificate.lossy_mse_bound
    assert bound is not None and bound >= exact * (1 - 1e-9)
    # It minimises the lossy MSE, so it lets less noise through at 0.6 than the feasibility design.
    feasible = design(problem, DesignOptions(link_loss=0.6, noise=NOISE))
    assert exact <= sum(feasible.performance.lossy_steady_state_mse.values())


def test_fastest_with_loss_certifies_a_mean_square_rate_no_slower_than_the_feasibility_design():
    problem = lossy_ring_problem(3)
    fastest = design(problem, DesignOptions(link_loss=0.6, objective="fastest"))
    feasible = design(problem, DesignOptions(link_loss=0.6))
    assert fastest.outcome == "feasible", fastest.message
    S, changes = error_and_losses(problem, fastest)
    exact = radius(dense_map(S, changes, 0.6))
    assert exact <= fastest.certificate.mean_square_rate**2 * (1 + 1e-9) < 1
    assert exact <= feasible.performance.mean_square_spectral_radius * (1 + 1e-9)
    assert fastest.certificate.mean_square_rate < 1


@pytest.mark.parametrize(
    ("link_loss", "field"),
    [
        (1.0, "options.link_loss"),
        (-0.1, "options.link_loss"),
        ({"1->3": 0.1}, "options.link_loss['1->3']"),  # G_b has no edge 1 → 3
        ({"1->2": 1.5}, "options.link_loss['1->2']"),
    ],
)
def test_bad_link_loss_values_are_field_errors_naming_the_key(link_loss, field):
    document = paper_document("gb")
    document.setdefault("options", {})["link_loss"] = link_loss
    with pytest.raises(ProblemError) as refused:
        parse_problem(document)
    assert [error.field for error in refused.value.errors] == [field]


def test_a_link_loss_per_edge_is_one_probability_per_edge_unlisted_edges_zero():
    problem = modal_ring().with_options(DesignOptions(link_loss={"1->2": 0.3, "3->1": 0.1}))
    assert problem.link_loss.tolist() == [0.3, 0.0, 0.1, 0.0, 0.0, 0.0]
    assert problem.loses_messages and not modal_ring().with_options(DesignOptions(link_loss=0.0)).loses_messages


@pytest.mark.parametrize("goal", ["feasible", "min_variance"])
def test_without_loss_the_compiled_program_is_exactly_todays(goal):
    """link_loss None and link_loss 0 give the same Clarabel input, entry for entry."""
    base = lossy_ring_problem(3).with_options(DesignOptions(noise=NOISE))
    zero = base.with_options(DesignOptions(noise=NOISE, link_loss=0.0))

    def data(problem):
        compiled = BlockProgram(problem, goal, plant_scaled=True)._program.get_problem_data("CLARABEL")[0]
        return {key: compiled[key].toarray() if hasattr(compiled[key], "toarray") else compiled[key] for key in "Abc"}

    before, after = data(base), data(zero)
    for key in "Abc":
        np.testing.assert_array_equal(before[key], after[key])


def test_lossy_rungs_and_refusals():
    problem = lossy_ring_problem(3)
    lossy = plan(problem, DesignOptions(link_loss=0.6, objective="fastest"))
    assert all("mean-square LMI at options.link_loss" in rung.reason for rung in lossy.rungs)
    assert "polish" not in [rung.program.value for rung in lossy.rungs]  # it lowers ρ(S), not ρ(T_p)
    noise = {"process": 0.01, "measurement": 0.1}
    lossy_variance = plan(problem, DesignOptions(link_loss=0.6, objective="min_variance", noise=noise)).programs
    assert "min_variance_descent" not in lossy_variance  # it lowers the MSE without loss, not the lossy MSE
    assert "min_variance_descent" in plan(problem, DesignOptions(objective="min_variance", noise=noise)).programs
    # feasible with loss: the block-diagonal programs, not Algorithm 1 (which has no lossy variant)
    assert plan(problem, DesignOptions(link_loss=0.6)).stages == ("feasible",)
    for lyapunov in ("full", "factor_width"):
        with pytest.raises(ProblemError) as refused:
            plan(problem, DesignOptions(link_loss=0.6, lyapunov=lyapunov))
        assert [error.field for error in refused.value.errors] == ["options.link_loss"]


def test_a_removed_edge_takes_its_link_loss_with_it():
    problem = modal_ring().with_options(DesignOptions(link_loss={"1->2": 0.3, "3->1": 0.1}))
    changed = apply_change(problem, EdgeChange(kind="remove_edge", source="1", target="2"))
    assert changed.options.link_loss == {"3->1": 0.1}
    assert changed.link_loss.tolist() == [0.0, 0.1, 0.0, 0.0, 0.0]


def test_verified_gains_that_are_not_mean_square_stable_at_the_loss_end_not_found():
    """The outcome rests on the exact test: the default design's gains (margin 0.16) offered at link_loss 0.6."""
    problem = lossy_ring_problem(3)
    gains = design(problem).gains.to_gains(problem)
    lossy = problem.with_options(DesignOptions(link_loss=0.6))
    identity = np.eye(problem.stacked_states)
    result = DesignRun(lossy, None, None).conclude(Iterate(identity, identity, gains), "offered")
    assert result.outcome == "not_found" and result.gains is None
    assert "not mean-square stable at options.link_loss" in result.message
    S, changes = error_and_losses(problem, design(problem))
    assert radius(dense_map(S, changes, 0.6)) >= 1  # the independent map agrees


def test_the_final_gains_exact_mean_square_test_is_computed_once(monkeypatch):
    """The ρ(T_p) the outcome rests on is the one performance reports: one computation for the final gains."""
    from dse_engine.checks.second_moment import SecondMoment

    problem = lossy_ring_problem(3).with_options(DesignOptions(link_loss=0.6))
    designed = design(problem)
    assert designed.outcome == "feasible", designed.message
    calls = []
    real = SecondMoment.spectral_radius

    def counted(moment, loss, *args, **kwargs):
        calls.append(loss.tolist())
        return real(moment, loss, *args, **kwargs)

    monkeypatch.setattr(SecondMoment, "spectral_radius", counted)
    identity = np.eye(problem.stacked_states)  # a Q that proves nothing: the outcome rests on the exact test alone
    point = Iterate(identity, identity, designed.gains.to_gains(problem))
    result = DesignRun(problem, None, None).conclude(point, "offered again")
    # at options.link_loss once (the margin's evaluations are at other, uniform probabilities)
    assert result.outcome == "feasible" and calls.count(problem.link_loss.tolist()) == 1
    assert result.performance.mean_square_spectral_radius == designed.performance.mean_square_spectral_radius


def test_designing_for_a_light_loss_keeps_the_default_design_when_its_margin_is_larger():
    """On G_b at p = 0.005 the lossy SDP's gains tolerate loss up to 0.0067 against the default design's 0.0099, for
    a lossy MSE 1.2 % lower: feasible keeps the larger margin, and says what each gives."""
    problem = paper_problem("gb").with_options(DesignOptions(link_loss=0.005, noise=NOISE))
    result = design(problem)
    assert result.outcome == "feasible", result.message
    assert [row.program for row in result.history] == ["block_diagonal", "lossless_default"]
    assert result.performance.loss_margin == pytest.approx(0.0099, abs=2e-4)
    assert "kept over the design for the loss" in result.message
    assert "loss margin 0.00665 for the design for the loss, 0.009901 for the default design" in result.message
    assert "exact lossy MSE" in result.message
    assert result.performance.mean_square_spectral_radius < 1  # the exact test at p, from the returned gains
    # min_variance compares the exact lossy MSE: the default is its last candidate
    noisy = DesignOptions(link_loss=0.005, objective="min_variance", noise=NOISE)
    assert plan(paper_problem("gb"), noisy).programs[-1] == "lossless_default"
    assert "lossless_default" not in plan(paper_problem("gb"), DesignOptions(link_loss=0.005, rate=0.9)).programs
