"""Loss margin and loss floor: the matrix-free second-moment map against the dense Kronecker map."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_engine import Gains, Problem, design, error_matrix
from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.loss import MARGIN_TOLERANCE, loss_floor, loss_margin
from dse_engine.checks.performance import performance
from dse_engine.checks.second_moment import SecondMoment, second_moment_map
from dse_engine.examples import paper_problem
from dse_engine.model.options import DesignOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import unstable_ring_problem


def random_ring(seed: int, nodes: int = 3, states: int = 2, unstable: float = 1.6) -> tuple[Problem, Gains]:
    """A ring (plus a chord from 4 nodes) where node i sees state i mod n; gains from a design, else random."""
    problem = unstable_ring_problem(seed, nodes, states, unstable)
    return problem, design(problem).numeric_gains(problem)


def dense_map(problem: Problem, gains: Gains, p: float) -> np.ndarray:
    """E[S_θ ⊗ S_θ] written out from the loss model: a lost j → i moves K_ij = S_ij onto block (i, i)."""
    n = problem.n_states
    S = error_matrix(problem, gains)
    lost = []
    for j, i in problem.edges:
        G = np.zeros_like(S)
        G[i * n : (i + 1) * n, i * n : (i + 1) * n] = S[i * n : (i + 1) * n, j * n : (j + 1) * n]
        G[i * n : (i + 1) * n, j * n : (j + 1) * n] = -S[i * n : (i + 1) * n, j * n : (j + 1) * n]
        lost.append(G)
    mean = S + p * sum(lost)
    return np.kron(mean, mean) + p * (1 - p) * sum(np.kron(G, G) for G in lost)


def dense_radius(problem: Problem, gains: Gains, p: float) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(dense_map(problem, gains, p)))))


def dense_lyapunov_stable(problem: Problem, gains: Gains, p: float) -> bool:
    """ρ(T) < 1 iff X − T(X) = I has a solution X ≻ 0 (T is a positive map): one dense LU, no eigenvalues."""
    d = problem.stacked_states
    X = np.linalg.solve(np.eye(d * d) - dense_map(problem, gains, p), np.eye(d).reshape(-1)).reshape(d, d)
    return bool(np.all(np.isfinite(X)) and np.linalg.eigvalsh((X + X.T) / 2)[0] > 0)


def dense_margin(problem: Problem, gains: Gains, grid: int = 8, tolerance: float = 2e-4, stable=None) -> float:
    """First crossing of ρ = 1 from p = 0: a grid on [0, 1], then bisection; ``stable(p)`` by dense eigenvalues
    unless given."""
    if stable is None:

        def stable(p: float) -> bool:
            return dense_radius(problem, gains, p) < 1

    points = np.linspace(0, 1, grid + 1)[1:]
    lo = 0.0
    for hi in points:
        if not stable(hi):
            break
        lo = hi
    else:
        return 1.0
    while hi - lo > tolerance:
        middle = (lo + hi) / 2
        lo, hi = (middle, hi) if stable(middle) else (lo, middle)
    return lo


@pytest.mark.parametrize("seed", range(4))
def test_the_structured_map_is_the_dense_kronecker_map(seed):
    problem, gains = random_ring(seed, nodes=3 + seed % 2, states=2 + seed % 3)
    rng = np.random.default_rng(seed)
    loss = rng.uniform(0, 1, len(problem.edges))
    moment = Evaluation(problem, gains).moment
    d = moment.size
    X = rng.standard_normal((d, d))
    # the dense map with per-edge probabilities, from second_moment_map
    T = second_moment_map(problem, gains, loss)
    expected = (T @ X.reshape(-1)).reshape(d, d)
    assert_allclose(moment.apply(X, loss), expected, rtol=0, atol=1e-10 * np.abs(expected).max())
    uniform = np.full(len(problem.edges), 0.3)
    assert_allclose(
        moment.apply(X, uniform).reshape(-1), dense_map(problem, gains, 0.3) @ X.reshape(-1), rtol=0, atol=1e-10 * d
    )


@pytest.mark.parametrize("seed", range(3))
def test_the_spectral_radius_of_the_second_moment_map_is_that_of_the_dense_map(seed):
    """ρ(T) by ARPACK on the symmetric matrices is ρ of the dense Kronecker map, on rings whose symmetric maps
    (dimension 78–171) go past the tiny-map shortcut."""
    problem, gains = random_ring(seed, nodes=4, states=3 + seed % 2)
    loss = np.full(len(problem.edges), 0.1)
    expected = np.max(np.abs(np.linalg.eigvals(dense_map(problem, gains, 0.1))))
    assert Evaluation(problem, gains).moment.spectral_radius(loss).value == pytest.approx(expected, rel=1e-8)


def test_the_formed_map_agrees_with_arpack_on_the_paper_case(monkeypatch):
    """G_b's default design at p = 0.001 (symmetric map of dimension 325): with ARPACK cut to one restart, the
    formed map answers, and gives ARPACK's ρ(T)."""
    from dse_engine.checks import second_moment

    problem = paper_problem("gb")
    gains = design(problem).numeric_gains(problem)
    loss = np.full(len(problem.edges), 0.001)
    arpack = Evaluation(problem, gains).moment.spectral_radius(loss).value
    formed = []
    original = SecondMoment._formed

    def spy(moment, *args):
        formed.append(original(moment, *args))
        return formed[-1]

    monkeypatch.setattr(second_moment, "DENSE_AFTER", 1)
    monkeypatch.setattr(SecondMoment, "_formed", spy)
    assert Evaluation(problem, gains).moment.spectral_radius(loss).value == pytest.approx(arpack, rel=1e-8)
    assert len(formed) == 1


@pytest.mark.parametrize("seed", range(3))
def test_the_structured_stationary_second_moment_is_the_dense_solve(seed):
    """Σ = T(Σ) + V by GMRES on the spread alone against the dense (I − T) vec Σ = vec V, per-edge losses."""
    problem, gains = random_ring(seed, nodes=4, states=2 + seed)
    rng = np.random.default_rng(seed)
    loss = rng.uniform(0, 0.2, len(problem.edges))
    d = problem.stacked_states
    F = rng.standard_normal((d, d))
    V = F @ F.T
    T = second_moment_map(problem, gains, loss)
    assert np.max(np.abs(np.linalg.eigvals(T))) < 1
    expected = np.linalg.solve(np.eye(d * d) - T, V.reshape(-1)).reshape(d, d)
    assert_allclose(
        Evaluation(problem, gains).moment.stationary(loss, V), expected, rtol=0, atol=1e-8 * np.abs(expected).max()
    )


def test_the_loss_floor_of_g_b_is_one_percent():
    assert loss_floor(paper_problem("gb")) == pytest.approx(0.01, rel=1e-9)


@pytest.mark.parametrize("case", ["gb", "ga_c4prime"])
def test_the_paper_designs_margin_agrees_with_a_dense_bisection(case, paper_designs):
    problem, result = paper_designs(case)
    gains = result.numeric_gains(problem)
    margin = loss_margin(problem, gains)
    assert margin.value == pytest.approx(dense_margin(problem, gains), abs=2e-3)
    assert margin.value <= loss_floor(problem)
    assert margin.value == pytest.approx(0.0099, abs=MARGIN_TOLERANCE)
    # a design reports it when asked for (options.loss_margin), and says how to ask otherwise
    asked = performance(problem.with_options(DesignOptions(loss_margin=True)), gains)
    assert asked.loss_margin == margin.value and asked.loss_floor == loss_floor(problem)
    assert result.performance.loss_margin is None and "options.loss_margin = true" in result.performance.loss_note


@pytest.mark.parametrize("seed", range(6))
def test_the_margin_of_small_rings_agrees_with_a_dense_bisection(seed):
    problem, gains = random_ring(seed, nodes=3 + seed % 2, unstable=1.2 + 0.4 * seed)
    margin = loss_margin(problem, gains)
    assert margin.value is not None
    assert margin.value == pytest.approx(dense_margin(problem, gains), abs=2e-3)


def test_the_margin_at_n_x_30_agrees_with_dense_linear_algebra():
    """Where the dense map (900 × 900) is still formed: a bisection on the dense Lyapunov test, and dense
    eigenvalues either side of the margin."""
    problem, gains = random_ring(2, nodes=6, states=5)
    assert problem.stacked_states == 30
    margin = loss_margin(problem, gains)
    assert margin.value is not None and margin.note is None
    reference = dense_margin(problem, gains, stable=lambda p: dense_lyapunov_stable(problem, gains, p))
    assert margin.value == pytest.approx(reference, abs=2e-3)
    assert dense_radius(problem, gains, margin.value) < 1 <= dense_radius(problem, gains, margin.value + 2e-3)


@pytest.mark.parametrize("seed", range(12))
def test_the_margin_never_exceeds_the_floor(seed):
    problem, gains = random_ring(100 + seed, nodes=3 + seed % 3, states=2 + seed % 2, unstable=1.05 + 0.3 * seed)
    margin = loss_margin(problem, gains)
    floor = loss_floor(problem)
    assert margin.value is not None and 0 <= margin.value <= floor <= 1
    assert np.max(np.abs(np.linalg.eigvals(dense_map(problem, gains, margin.value)))) < 1 + 1e-8  # the stable end


def test_a_stable_plant_has_no_floor():
    problem, gains = random_ring(7, unstable=0.5)
    assert loss_floor(problem) == 1.0
    assert loss_margin(problem, gains).value <= 1.0


def test_the_simulated_second_moment_stays_bounded_at_half_the_margin(paper_designs):
    from dse_engine.simulation.stochastic import StochasticOptions, simulate_stochastic

    problem, result = paper_designs("gb")
    margin = loss_margin(problem, result.numeric_gains(problem)).value
    options = StochasticOptions(noise={"process": 0.01, "measurement": 0.1}, link_loss=margin / 2, runs=50, seed=3)
    simulated = simulate_stochastic(problem, result.numeric_gains(problem), 2000, options)
    assert simulated.precision_note is None
    assert all(value is not None and np.isfinite(value) for value in simulated.steady_state_mse.values())
