"""min_variance reaches a local optimum of the exact MSE: the descent after its SDP, its gradient, its certificate.

Every figure is re-computed here from the returned gains (steady_state_covariance of their S and V), and
the reference for "optimal" is the information floor, a Kalman computation independent of the design: no
gains of any kind have a lower MSE, so a design within 1 % of it is within 1 % of every local optimum.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import minimize

from dse_engine import DesignOptions, Problem, design, paper_problem
from dse_engine.checks.information_floor import information_floor_mse
from dse_engine.checks.performance import noise_covariance, steady_state_covariance
from dse_engine.checks.verification import error_dynamics, spectral_radius, verify
from dse_engine.model.gains import Gains, error_matrix
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.descent import descend, relative_gradient_norm
from dse_engine.synthesis.structured_gains import StructuredGains
from dse_engine.synthesis.variance_descent import certify, exact_mse_and_gradient, minimise_mse

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from problems import STIFF_PROBLEMS

NOISE = {"process": 0.01, "measurement": 0.1}
STIFF = {name: build for name, build in STIFF_PROBLEMS.items()}


def ring(A, C, options: DesignOptions | None = None) -> Problem:
    ids = [str(i + 1) for i in range(len(C))]
    edges = [(ids[i], ids[(i + 1) % len(C)]) for i in range(len(C))]
    options = options or DesignOptions(objective="min_variance", noise=NOISE)
    return Problem.build(np.asarray(A, float), [np.atleast_2d(c) for c in C], edges, options=options)


def modal_ring(options: DesignOptions | None = None) -> Problem:
    """5 nodes on a ring, node i measuring the i-th modal coordinate of a plant with modes 1.3, −1.1, 0.9, 0.5, 1.05."""
    T = np.random.default_rng(0).normal(size=(5, 5))
    modes = np.diag([1.3, -1.1, 0.9, 0.5, 1.05])
    return ring(T @ modes @ np.linalg.inv(T), list(np.linalg.inv(T)), options)


def hidden_mode_plant() -> Problem:
    """3 nodes on a ring; an unstable 3-state part all sensors see in part, and a stable mode (0.8) none sees."""
    rng = np.random.default_rng(1)
    A = np.zeros((4, 4))
    A[:3, :3] = rng.normal(size=(3, 3))
    A[:3, :3] *= 1.2 / spectral_radius(A[:3, :3])
    A[3, 3], A[3, :3] = 0.8, 0.5 * rng.normal(size=3)
    return ring(A, [np.r_[rng.normal(size=3), 0.0] for _ in range(3)])


def exact_mse(problem: Problem, gains: Gains) -> float:
    S = error_matrix(problem, gains)
    return float(np.trace(steady_state_covariance(S, noise_covariance(problem, gains))))


def sdp_alone_mse(problem: Problem) -> float:
    """The exact MSE of the min-variance SDP's own gains, as min_variance solves it first."""
    program = BlockProgram(problem, "min_variance", plant_scaled=True)
    assert program.solve().usable
    return exact_mse(problem, program.iterate().gains)


def random_stable_gains(rng: np.random.Generator, problem: Problem) -> Gains:
    """Gains with a random W (rows summing to 1 on the graph) and random L, M, scaled until ρ(S) < 1."""
    N, n = problem.n_nodes, problem.n_states
    W = np.eye(N)
    for j, i in problem.edges:
        W[i, j] = rng.uniform(0.1, 0.4)
        W[i, i] -= W[i, j]
    L = [-0.5 * rng.normal(size=(n, c.shape[0])) for c in problem.C]
    M = [0.1 * rng.normal(size=(n, n)) for _ in problem.edges]
    while spectral_radius(error_matrix(problem, gains := Gains(W=W, L=tuple(L), M=tuple(M)))) >= 0.95:
        L, M = [0.5 * gain for gain in L], [0.5 * gain for gain in M]  # towards W⊗A, whose ρ is ρ(A) = 0.8
    return gains


def small_random_problem(rng: np.random.Generator) -> Problem:
    A = rng.normal(size=(2, 2))
    A *= 0.8 / spectral_radius(A)
    return ring(A, [rng.normal(size=(1, 2)) for _ in range(3)])


def test_structured_gains_build_the_error_matrix_and_round_trip():
    rng = np.random.default_rng(3)
    problem = small_random_problem(rng)
    gains = random_stable_gains(rng, problem)
    vector = StructuredGains(problem, gains.W)
    theta = vector.pack(gains)
    assert theta.size == sum(c.shape[0] for c in problem.C) * 2 + 4 * len(problem.edges)
    assert_allclose(vector.pack(vector.unpack(theta)), theta, rtol=0, atol=0)
    assert_allclose(vector.error_matrix(gains), error_matrix(problem, gains), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_adjoint_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    problem = small_random_problem(rng)
    gains = random_stable_gains(rng, problem)
    assert spectral_radius(error_matrix(problem, gains)) < 1
    value, gradient = exact_mse_and_gradient(problem, gains)
    assert_allclose(value, exact_mse(problem, gains), rtol=1e-10)
    vector = StructuredGains(problem, gains.W)
    theta, analytic = vector.pack(gains), vector.pack(gradient)
    numeric = np.empty_like(theta)
    for k in range(theta.size):
        step = np.zeros_like(theta)
        step[k] = 1e-6 * max(1.0, abs(theta[k]))
        numeric[k] = (
            exact_mse(problem, vector.unpack(theta + step)) - exact_mse(problem, vector.unpack(theta - step))
        ) / (2 * step[k])
    assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-7 * value)


def test_the_descent_never_returns_a_higher_mse_and_stays_below_its_limit():
    rng = np.random.default_rng(4)
    problem = small_random_problem(rng)
    gains = random_stable_gains(rng, problem)
    start = exact_mse(problem, gains)
    found = minimise_mse(problem, gains, limit=0.9)
    descended, mse = found.gains, found.mse
    assert_allclose(mse, exact_mse(problem, descended), rtol=1e-9)
    assert mse < start
    assert spectral_radius(error_matrix(problem, descended)) < 0.9
    assert minimise_mse(problem, descended, limit=0.9).mse <= mse  # from where it stopped: no worse


@pytest.mark.parametrize("build", [modal_ring, hidden_mode_plant], ids=["modal_ring", "hidden_mode"])
def test_min_variance_reaches_the_optimum_where_the_sdp_alone_does_not(build):
    problem = build()
    result = design(problem)
    gains = result.numeric_gains(problem)
    assert verify(problem, gains).passed
    mse = exact_mse(problem, gains)
    floor = sum(information_floor_mse(problem).values())
    # The case is one where the SDP alone is far from optimal …
    assert sdp_alone_mse(problem) > 1.05 * mse
    # … and the design is within 1 % of every estimator's floor, so of every local optimum, never below it.
    assert floor * (1 - 1e-9) <= mse <= 1.01 * floor
    assert_allclose(sum(result.performance.steady_state_mse.values()), mse, rtol=1e-6)
    assert "min_variance_descent" in [row.program for row in result.history]
    # The certificate is the descended gains' own, re-checked: a full Q whose bound is (nearly) the exact MSE.
    certificate = result.certificate
    assert certificate.lyapunov == "full"
    assert mse <= certificate.mse_bound <= 1.02 * mse
    assert spectral_radius(error_matrix(problem, gains)) <= certificate.rate_bound < 1


def test_where_the_floor_is_out_of_reach_no_independent_search_improves_by_one_percent():
    """A 3-node ring (node k measures state k mod 2, ρ(A) = 1.4) whose min_variance design ends a few % above the
    floor: BFGS with finite-difference gradients of the exact MSE (not the adjoint one), from the returned gains,
    finds no gains 1 % better."""
    A = np.random.default_rng(6).normal(size=(2, 2))
    A *= 1.4 / spectral_radius(A)
    problem = ring(A, [np.eye(2)[[k % 2]] for k in range(3)])
    result = design(problem)
    gains = result.numeric_gains(problem)
    mse = exact_mse(problem, gains)
    assert mse > 1.01 * sum(information_floor_mse(problem).values())
    vector = StructuredGains(problem, gains.W)

    def independent(theta: np.ndarray) -> float:
        candidate = vector.unpack(theta)
        S = error_matrix(problem, candidate)
        return exact_mse(problem, candidate) if spectral_radius(S) < 1 else np.inf

    found = minimize(independent, vector.pack(gains), method="BFGS", options={"maxiter": 200})
    assert found.fun >= mse / 1.01


@pytest.mark.parametrize("case", ["gb", "ga_c4prime"])
def test_min_variance_is_at_the_information_floor_on_the_paper_cases(case):
    problem = paper_problem(case).with_options(DesignOptions(objective="min_variance", noise=NOISE))
    result = design(problem)
    floor = information_floor_mse(problem)
    mse = exact_mse(problem, result.numeric_gains(problem))
    assert sum(floor.values()) * (1 - 1e-9) <= mse <= 1.001 * sum(floor.values())
    assert mse <= result.certificate.mse_bound


def test_a_required_rate_is_kept_by_the_descent():
    problem = modal_ring(DesignOptions(objective="min_variance", noise=NOISE, rate=0.9))
    result = design(problem)
    gains = result.numeric_gains(problem)
    assert verify(problem, gains).passed
    assert spectral_radius(error_matrix(problem, gains)) <= result.certificate.rate_bound <= 0.9
    assert exact_mse(problem, gains) <= result.certificate.mse_bound


def test_certify_without_a_rate_gives_the_stein_solution_whose_bound_is_the_exact_mse():
    rng = np.random.default_rng(5)
    problem = small_random_problem(rng)
    gains = random_stable_gains(rng, problem)
    dynamics = error_dynamics(problem, gains)
    S = dynamics.S
    X = certify(problem, dynamics)
    assert_allclose(X - S.T @ X @ S, np.eye(S.shape[0]), atol=1e-9)
    assert_allclose(np.trace(noise_covariance(problem, gains) @ X), exact_mse(problem, gains), rtol=1e-9)
    assert certify(problem, dynamics, rate=spectral_radius(S) * 0.99) is None  # no Q certifies a rate below ρ(S)


def test_descend_converges_on_an_ill_scaled_quadratic_and_keeps_out_of_its_barrier():
    """f = Σ d_k (θ_k − 1)² with d over eight decades, ∞ where θ_0 > 1.5: the relative gradient norm reaches
    10⁻⁶, no iterate leaves the region, and the report says so."""
    d = np.logspace(-4, 4, 12)
    seen = []

    def objective(theta):
        seen.append(theta[0])
        if theta[0] > 1.5:
            return np.inf, np.zeros_like(theta)
        return float(d @ (theta - 1) ** 2) + 1.0, 2 * d * (theta - 1)

    report = descend(objective, np.zeros(12), metric=np.diag(1 / (2 * d)) * 10)
    assert report.reason == "converged" and report.gradient_norm <= 1e-6
    value, gradient = objective(report.theta)
    assert relative_gradient_norm(report.theta, value, gradient) <= 1e-6
    assert_allclose(report.theta, 1.0, atol=1e-5)
    assert "relative gradient norm" in report.describe() and report.value <= report.start_value


def _independent_descent(problem: Problem, gains: Gains, steps: int = 300) -> float:
    """Plain backtracking gradient steps on the exact MSE (exact_mse_and_gradient), every iterate passing the
    independent verification (so among the gains a design may return); the MSE reached."""
    value, gradient = exact_mse_and_gradient(problem, gains)
    vector = StructuredGains(problem, gains.W)
    theta, g = vector.pack(gains), vector.pack(gradient)
    step = 1.0
    for _ in range(steps):
        for _ in range(60):
            candidate = vector.unpack(theta - step * g)
            trial = exact_mse_and_gradient(problem, candidate)
            decreases = trial is not None and trial[0] <= value - 1e-4 * step * float(g @ g)
            if decreases and verify(problem, candidate).passed:
                break
            step /= 2
        else:
            return value
        theta = theta - step * g
        value, g = trial[0], vector.pack(trial[1])
        step *= 4
    return value


@pytest.mark.parametrize("name", list(STIFF))
def test_min_variance_converges_on_stiff_plants(name):
    """Finely sampled, lightly damped plants (every |λ(A)| within 0.002 of 1): min_variance returns gains at which
    the exact-MSE gradient's relative norm is ≤ 10⁻⁶, or from which an independent descent (every iterate verified)
    lowers the MSE by less than 10⁻⁶ relative; and it is within 0.1 % of the information floor."""
    problem = STIFF[name](DesignOptions(objective="min_variance", noise=NOISE))
    result = design(problem)
    assert result.outcome == "feasible"
    gains = result.numeric_gains(problem)
    assert verify(problem, gains).passed
    mse, gradient = exact_mse_and_gradient(problem, gains)
    vector = StructuredGains(problem, gains.W)
    converged = relative_gradient_norm(vector.pack(gains), mse, vector.pack(gradient)) <= 1e-6
    assert converged or _independent_descent(problem, gains) >= mse * (1 - 1e-6)
    floor = sum(information_floor_mse(problem).values())
    assert floor * (1 - 1e-9) <= mse <= 1.001 * floor
    assert_allclose(sum(result.performance.steady_state_mse.values()), mse, rtol=1e-9)
    # the history says what the descent did
    (row,) = [row for row in result.history if row.program == "min_variance_descent"]
    for said in ("iterations", "exact MSE", "relative gradient norm", "stopped because"):
        assert said in row.note
    assert row.objective == pytest.approx(mse, rel=1e-9)


def test_descend_stops_on_its_budget_and_says_so():
    """The Rosenbrock valley from (−1.2, 1): with 3 iterations the budget stops it, and the report says which."""

    def rosenbrock(theta):
        x, y = theta
        value = (1 - x) ** 2 + 100 * (y - x * x) ** 2 + 1.0
        return value, np.array([-2 * (1 - x) - 400 * x * (y - x * x), 200 * (y - x * x)])

    short = descend(rosenbrock, np.array([-1.2, 1.0]), iterations=3)
    assert short.reason == "iterations" and short.iterations == 3 and "iteration budget" in short.describe()
    assert descend(rosenbrock, np.array([-1.2, 1.0]), evaluations=5).reason == "evaluations"
    full = descend(rosenbrock, np.array([-1.2, 1.0]))
    assert full.reason == "converged" and full.value < short.value <= short.start_value
    assert_allclose(full.theta, [1.0, 1.0], atol=1e-5)


def test_the_gradient_matches_finite_differences_on_a_stiff_plant():
    """At the stiff pair's min-variance SDP gains (the descent's start, 2 % above the floor; A's modes within 0.002
    of the unit circle), along random directions."""
    problem = STIFF["stiff_pair"](DesignOptions(objective="min_variance", noise=NOISE))
    program = BlockProgram(problem, "min_variance", plant_scaled=True)
    assert program.solve().usable
    gains = program.iterate().gains
    value, gradient = exact_mse_and_gradient(problem, gains)
    vector = StructuredGains(problem, gains.W)
    theta, analytic = vector.pack(gains), vector.pack(gradient)
    rng = np.random.default_rng(0)
    for _ in range(5):
        direction = rng.normal(size=theta.size)
        direction *= 1e-6 * np.linalg.norm(theta) / np.linalg.norm(direction)
        plus = exact_mse(problem, vector.unpack(theta + direction))
        minus = exact_mse(problem, vector.unpack(theta - direction))
        assert abs(analytic @ direction) > 1e-9 * value  # off the optimum: the derivative is resolved
        assert_allclose((plus - minus) / 2, analytic @ direction, rtol=1e-5)
