"""Bursty (Gilbert–Elliott) loss: the model, and the exact Markov analysis against independent computations.

The independent computation written here is the Markov jump system in its textbook form: the 2^E × 2^E
transition matrix of the joint chain formed outright and the mode-conditioned second-moment map as one dense
matrix over vec(Q_m), from S and G_k built by the observer's equations (tests/test_lossy_design.py).
"""

from __future__ import annotations

import sys
from itertools import product
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import ProblemError, StochasticOptions, design, paper_document, parse_problem, simulate_stochastic
from dse_engine.checks.critical_curve import RELATIVE_TOLERANCE, critical_curve, radius_grid
from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.fourth_moment import fourth_moment
from dse_engine.checks.markov_loss import MarkovLoss
from dse_engine.checks.performance import performance
from dse_engine.checks.second_moment import noise_input
from dse_engine.io.plots import critical_curve_figure, render
from dse_engine.model.loss_model import EdgeChains, GilbertElliott, edge_chains
from dse_engine.model.options import DesignOptions, NoiseSpec
from dse_engine.studies.changes import apply_change, candidate_changes
from dse_engine.studies.study import study
from dse_engine.studies.wording import describe

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import unstable_ring_problem
from test_lossy_design import error_and_losses

NOISE = NoiseSpec(process=0.01, measurement=0.1)
BURSTY = {"model": "gilbert_elliott", "p_fail": 0.03, "p_recover": 0.3}  # mean loss 1/11, bursts of 3.3


@pytest.fixture(scope="module")
def ring():
    """An unstable 3-node ring (3 edges, N·n_x = 6) and its default design's gains."""
    problem = unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(noise=NOISE))
    result = design(problem)
    return problem, result.numeric_gains(problem), result


def chains(a, b) -> EdgeChains:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return EdgeChains(a, b, np.array([GilbertElliott(x, y).mean_loss for x, y in zip(a, b, strict=True)]))


def brute_force(problem, result, chain: EdgeChains) -> tuple[float, np.ndarray]:
    """ρ of the mode-conditioned second-moment map and the stationary E[e eᵀ], every edge a mode, dense."""
    S, changes = error_and_losses(problem, result)
    gains = result.numeric_gains(problem)
    modes = list(product((0, 1), repeat=len(changes)))
    P = np.ones((1, 1))
    pi = np.ones(1)
    for a, b, p in zip(chain.p_fail, chain.p_recover, chain.mean_loss, strict=True):
        P = np.kron(P, np.array([[1 - a, a], [b, 1 - b]]))
        pi = np.kron(pi, np.array([1 - p, p]))
    blocks = [np.kron(A, A) for A in (S + sum(s * G for s, G in zip(m, changes, strict=True)) for m in modes)]
    d2 = S.size
    L = np.zeros((len(modes) * d2, len(modes) * d2))
    for to in range(len(modes)):
        for come in range(len(modes)):
            L[to * d2 : (to + 1) * d2, come * d2 : (come + 1) * d2] = P[come, to] * blocks[come]
    V = noise_input(problem, gains, problem.noise)
    forcing = np.concatenate([(P[:, to] @ pi) * V.ravel() for to in range(len(modes))])
    Q = np.linalg.solve(np.eye(L.shape[0]) - L, forcing).reshape(len(modes), *S.shape)
    return float(np.max(np.abs(np.linalg.eigvals(L)))), Q.sum(axis=0)


def test_the_two_forms_of_a_chain_and_independent_loss_as_a_chain():
    chain = GilbertElliott.from_means(0.1, 4.0)
    assert chain.p_recover == pytest.approx(0.25) and chain.p_fail == pytest.approx(0.1 * 0.25 / 0.9)
    assert chain.mean_loss == pytest.approx(0.1) and chain.mean_burst == pytest.approx(4.0)
    p = GilbertElliott.independent(0.2)
    assert p.mean_loss == pytest.approx(0.2) and p.mean_burst == pytest.approx(1.25)
    rates = parse_problem({**paper_document("gb"), "options": {"link_loss": BURSTY}})
    means = parse_problem(
        {
            **paper_document("gb"),
            "options": {"link_loss": {"model": "gilbert_elliott", "mean_loss": 1 / 11, "mean_burst": 1 / 0.3}},
        }
    )
    assert_allclose(means.link_chains.p_fail, rates.link_chains.p_fail, rtol=1e-12)
    assert_allclose(rates.link_loss, 1 / 11) and rates.bursty_loss
    per_edge = parse_problem({**paper_document("gb"), "options": {"link_loss": {"1->2": BURSTY, "2->3": 0.2}}})
    assert per_edge.link_chains.bursty.sum() == 1 and per_edge.link_loss.max() == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("link_loss", "field"),
    [
        ({**BURSTY, "p_fail": 1.5}, "options.link_loss.p_fail"),
        ({"1->2": {**BURSTY, "p_recover": 0}}, "options.link_loss['1->2'].p_recover"),
        ({"model": "gilbert_elliott", "p_fail": 0.1}, "options.link_loss"),  # p_recover missing
        ({**BURSTY, "mean_loss": 0.1}, "options.link_loss"),  # both forms
        ({"model": "gilbert_elliott", "mean_loss": 0.9, "mean_burst": 2}, "options.link_loss"),  # needs a > 1
        ({"model": "markov", "p_fail": 0.1, "p_recover": 0.5}, "options.link_loss.model"),
        ({"1->3": BURSTY}, "options.link_loss['1->3']"),  # G_b has no edge 1 → 3
    ],
)
def test_bad_loss_chains_are_field_errors_naming_the_field(link_loss, field):
    with pytest.raises(ProblemError) as refused:
        parse_problem({**paper_document("gb"), "options": {"link_loss": link_loss}})
    assert [error.field for error in refused.value.errors] == [field]


def test_independent_loss_as_chains_reproduces_the_independent_figures(ring):
    problem, gains, _ = ring
    p = np.array([0.1, 0.05, 0.2])
    evaluation = Evaluation(problem, gains)
    expected, _ = evaluation.lossy_mse(p)
    markov = MarkovLoss(evaluation.moment, chains(p, 1 - p), every_edge=True)  # every edge a mode: 8 modes
    assert markov.modes == 8
    assert markov.radius().value == pytest.approx(evaluation.mean_square(p).value, abs=1e-9)
    sigma, _ = markov.covariance(noise_input(problem, gains, problem.noise))
    n = problem.n_states
    assert_allclose([np.trace(sigma[i * n : (i + 1) * n, i * n : (i + 1) * n]) for i in range(3)], expected, atol=1e-9)
    # and written as gilbert_elliott in the options, the reported figures are the same
    spec = {
        f"{s + 1}->{t + 1}": {"model": "gilbert_elliott", "p_fail": float(q), "p_recover": float(1 - q)}
        for (s, t), q in zip(problem.edges, p, strict=True)
    }
    as_chains = performance(problem.with_options(DesignOptions(noise=NOISE, link_loss=spec)), gains)
    as_numbers = performance(
        problem.with_options(DesignOptions(noise=NOISE, link_loss=dict(zip(spec, p.tolist(), strict=True)))), gains
    )
    assert as_chains.loss_model == "independent"
    assert as_chains.mean_square_spectral_radius == pytest.approx(as_numbers.mean_square_spectral_radius, abs=1e-9)
    for node, value in as_numbers.lossy_steady_state_mse.items():
        assert as_chains.lossy_steady_state_mse[node] == pytest.approx(value, abs=1e-9)


def test_the_markov_analysis_is_the_dense_jump_system_and_memoryless_edges_need_no_mode(ring):
    problem, gains, result = ring
    # two bursty edges and a memoryless one
    chain = chains([0.03, 0.1, 0.05], [0.3, 0.9, 0.6])
    radius, sigma = brute_force(problem, result, chain)
    evaluation = Evaluation(problem, gains)
    reduced = MarkovLoss(evaluation.moment, chain)
    assert reduced.modes == 2 ** int(chain.bursty.sum()) == 4
    assert reduced.radius().value == pytest.approx(radius, abs=1e-9)
    reduced_sigma, _ = reduced.covariance(noise_input(problem, gains, problem.noise))
    assert_allclose(reduced_sigma, sigma, atol=1e-9)


def test_a_design_for_bursty_loss_reports_the_exact_markov_figures(ring):
    problem, _, _ = ring
    bursty = problem.with_options(DesignOptions(noise=NOISE, link_loss=BURSTY))
    result = design(bursty)
    assert result.outcome == "feasible"
    gains = result.numeric_gains(bursty)
    radius, sigma = brute_force(bursty, result, bursty.link_chains)
    figures = result.performance
    assert figures.loss_model == "gilbert_elliott" and "Gilbert–Elliott" in figures.loss_note
    assert figures.mean_square_spectral_radius == pytest.approx(radius, abs=1e-9) and radius < 1
    n = bursty.n_states
    for i, node in enumerate(bursty.node_ids):
        assert figures.lossy_steady_state_mse[node] == pytest.approx(
            np.trace(sigma[i * n : (i + 1) * n, i * n : (i + 1) * n]), abs=1e-9
        )
    assert result.certificate.mean_square_rate is None  # Q certifies independent loss only
    assert "Markov jump system's second-moment test proves them mean-square stable" in result.message
    # bursts at the same mean loss cost more than independent loss
    independent = Evaluation(bursty, gains).lossy_mse(bursty.link_loss)[0].sum()
    assert sum(figures.lossy_steady_state_mse.values()) > 1.2 * independent


def test_long_bursts_cross_the_loss_floor_and_such_a_design_is_refused_with_the_reason():
    """G_b's λ = 10 is seen by node 1 alone, with one in-edge: bad spells that last (1 − b ≥ 10⁻²) make every
    gain mean-square unstable, however rare (a = 10⁻⁴, mean loss 10⁻²)."""
    document = paper_document("gb")
    document["options"] = {"link_loss": {"model": "gilbert_elliott", "p_fail": 1e-4, "p_recover": 0.98}}
    problem = parse_problem(document)
    with pytest.raises(ProblemError) as refused:
        design(problem)
    assert [error.field for error in refused.value.errors] == ["options.link_loss"]
    assert "keeps losing its in-message" in refused.value.errors[0].message


def test_other_objectives_and_too_many_bursty_edges_are_refused(ring):
    problem, _, _ = ring
    fastest = DesignOptions(noise=NOISE, link_loss=BURSTY, objective="fastest")
    with pytest.raises(ProblemError) as refused:
        design(problem.with_options(fastest))
    assert [error.field for error in refused.value.errors] == ["options.objective"]
    evaluation = Evaluation(problem, design(problem).numeric_gains(problem))
    many = 13
    markov = MarkovLoss(evaluation.moment, chains(np.full(5, 0.03), np.full(5, 0.3)))
    assert markov.refusal is None
    wide = unstable_ring_problem(1, many, 1, 1.1)
    wide_markov = MarkovLoss(
        Evaluation(wide, design(wide).numeric_gains(wide)).moment,
        chains(np.full(many + 1, 0.03), np.full(many + 1, 0.3)),
    )
    assert wide_markov.radius().value is None and "2^14 loss modes" in wide_markov.radius().reason


def _monte_carlo(problem, gains, link_loss, steps: int):
    """10⁴ runs from e(0) = 0: the window t = steps/2..steps starts after the transient (ρ^(steps/2) ≤ 1 %)."""
    options = StochasticOptions(noise={"process": 0.01, "measurement": 0.1}, link_loss=link_loss, runs=10_000, seed=4)
    zero = np.zeros(problem.n_states)
    return simulate_stochastic(problem, gains, steps, options, x0=zero, xhat0=zero)


@pytest.mark.parametrize("burst", [1.0, 3.3, 10.0])
def test_the_exact_bursty_mse_agrees_with_monte_carlo_on_a_small_ring(burst):
    """Mean loss 10 % in bursts of 1 to 10 steps on every edge of a ring whose plant is barely unstable
    (ρ of the Markov map up to 0.94), where the exact test proves E‖e‖⁴ bounded."""
    problem = unstable_ring_problem(0, 3, 2, 1.02, DesignOptions(noise=NOISE))
    gains = design(problem).numeric_gains(problem)
    link_loss = {"model": "gilbert_elliott", "mean_loss": 0.1, "mean_burst": burst}
    chain = edge_chains(link_loss, problem.node_ids, problem.edges, [], "link_loss")
    assert fourth_moment(problem, gains, chain).bounded is True
    result = _monte_carlo(problem, gains, link_loss, 160)
    exact = sum(result.exact_lossy_steady_state_mse.values())
    assert sum(result.steady_state_mse.values()) == pytest.approx(exact, rel=0.05)
    assert result.trust_note is None and result.realised_loss_rate == pytest.approx(0.1, rel=0.05)
    independent = Evaluation(problem, gains).lossy_mse(chain.mean_loss)[0].sum()
    assert (exact > independent) == (burst > 1 / 0.9)  # longer bursts than independent loss's 1/(1 − p) cost more


@pytest.mark.parametrize("burst", [1.0, 1.2])
def test_the_exact_bursty_mse_agrees_with_monte_carlo_on_g_b(paper_designs, burst):
    """G_b's default design with bursty loss on edge 3 → 4: losing it for good gives ρ = 2, so its bursts must be
    shorter than 4/3 steps ((1 − b)·2² < 1; ρ of the Markov map is 0.67 at 1.2); every other edge's bursts must
    be shorter still (1 − b < ρ(S with it lost)⁻², at most 1/9)."""
    problem, result = paper_designs("gb")
    gains = result.numeric_gains(problem)
    link_loss = {"3->4": {"model": "gilbert_elliott", "mean_loss": 0.01, "mean_burst": burst}}
    result = _monte_carlo(problem, gains, link_loss, 60)
    exact = sum(result.exact_lossy_steady_state_mse.values())
    assert sum(result.steady_state_mse.values()) == pytest.approx(exact, rel=0.05)


def test_an_unbounded_fourth_moment_is_stated_where_monte_carlo_misleads():
    """Bursts of 10 on a ring with ρ(A + L_iC_i) = 1.05 at a node that sees nothing of the unstable mode:
    0.9·1.05⁴ ≥ 1, so E‖e‖⁴ is unbounded although the MSE is finite (ρ of the Markov map 0.99)."""
    problem = unstable_ring_problem(0, 3, 2, 1.05)
    gains = design(problem).numeric_gains(problem)
    result = _monte_carlo(problem, gains, {"model": "gilbert_elliott", "mean_loss": 0.1, "mean_burst": 10}, 40)
    assert result.exact_lossy_steady_state_mse is not None
    assert "E‖e‖⁴ is unbounded" in result.trust_note and "keeps losing" in result.trust_note


def test_the_critical_curve_brackets_the_boundary_of_the_dense_jump_system(ring):
    """Each critical p_fail is stable and 1 % above it is not, by the dense jump system; where the floor argument
    answers 0 (no ρ computed), the dense ρ is ≥ 1 already at p_fail = 10⁻⁴; and the grid is ρ point by point."""
    problem, gains, result = ring
    recover = [0.2, 0.32, 0.9]
    curve = critical_curve(problem, gains, recover)
    assert curve.notes == []

    def dense(a, b):
        chain = EdgeChains.uniform(len(problem.edges), GilbertElliott(a, b))
        return brute_force(problem.with_options(DesignOptions(noise=NOISE)), result, chain)[0]

    checked = 0
    for b, a in zip(recover, curve.p_fail, strict=True):
        if a == 0.0:
            assert dense(1e-4, b) >= 1
        elif a < 1.0:
            assert dense(a, b) < 1 <= dense(a * (1 + RELATIVE_TOLERANCE), b)
            checked += 1
        else:
            assert dense(1.0, b) < 1
    assert checked >= 1, curve.p_fail  # the cases are chosen so that one crossing is bracketed
    grid = radius_grid(problem, gains, [1e-3, 0.1], recover)
    assert grid[2, 1] == pytest.approx(dense(0.1, recover[2]), abs=1e-9)  # rows: p_recover, columns: p_fail
    picture = render(critical_curve_figure(curve, grid, [1e-3, 0.1], width=640, height=400))
    assert picture[:8] == b"\x89PNG\r\n\x1a\n" and int.from_bytes(picture[16:20], "big") == 640


def test_a_design_for_bursty_loss_is_mean_square_stable_where_the_default_design_is_not(ring):
    """a = 0.5, b = 0.3 on every edge of the ring (mean loss 0.625 in bursts of 3.3): the default design's errors are
    not mean-square stable, the design for the bursty loss (the lossy program at the mean loss, accepted by the
    Markov test) is, both by the dense jump system."""
    problem, _, default = ring
    chain = {"model": "gilbert_elliott", "p_fail": 0.5, "p_recover": 0.3}
    bursty = problem.with_options(DesignOptions(noise=NOISE, link_loss=chain))
    assert brute_force(bursty, default, bursty.link_chains)[0] > 1
    result = design(bursty)
    assert result.outcome == "feasible"
    radius = brute_force(bursty, result, bursty.link_chains)[0]
    assert radius < 1 and result.performance.mean_square_spectral_radius == pytest.approx(radius, abs=1e-9)


def test_a_study_of_lossy_edges_makes_each_reliable_in_turn(ring):
    """reliable_edge tries each lossy edge without loss, the others' chains kept; each candidate's design is
    judged by the exact Markov test of its own loss model."""
    problem, _, _ = ring
    bursty = problem.with_options(problem.options.model_copy(update={"link_loss": BURSTY}))
    changes = candidate_changes(bursty, ["reliable-edge"])
    assert len(changes) == len(problem.edges)
    for change in changes:
        candidate = apply_change(bursty, change)
        k = problem.edges.index((problem.node_ids.index(change.source), problem.node_ids.index(change.target)))
        assert candidate.link_loss[k] == 0
        assert np.delete(candidate.link_loss, k) == pytest.approx(np.delete(bursty.link_loss, k), rel=1e-12)
        assert candidate.bursty_loss
    document = study(bursty, ["reliable_edge"], "feasible")
    assert len(document.results) == len(changes)
    for result in document.results:
        if result.outcome == "feasible":
            candidate = apply_change(bursty, result.change)
            assert candidate.link_chains is not None
            assert result.result["performance"]["mean_square_spectral_radius"] < 1
    assert {describe(result.change) for result in document.results} == {
        f"making edge {change.source}→{change.target} lose no message" for change in changes
    }
