"""Design objectives (fastest, min_variance, options.rate), certificates and performance figures.

Certificates are checked against the mathematics they claim: a rate bound λ
must satisfy SᵀQS ⪯ λ²Q and ρ(S) ≤ λ; an MSE bound must never be below the
exact steady-state MSE of the same gains (discrete Lyapunov equation).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.linalg import block_diag, expm, solve_discrete_lyapunov

from dse_engine import DesignOptions, Gains, Outcome, Problem, ProblemError, design, error_matrix, verify
from dse_engine.checks.kalman import steady_state_predictor
from dse_engine.checks.performance import (
    LARGE,
    certificate,
    mse_bound,
    noise_covariance,
    performance,
    rate_floor,
    steady_state_covariance,
    transient,
)
from dse_engine.checks.verification import MIN_DECREASE, certified_rate, spectral_radius
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.polish import full_certificate, polish
from dse_engine.synthesis.solver import USABLE_STATUSES, SolveReport

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import hard_ring_problem, ring_problem

NOISE = {"process": 0.01, "measurement": 0.1}
PROGRAMS = {
    "block_diagonal",
    "factor_width",
    "lmi_start",
    "ccl",
    "rate_retry",
    "continuation",
    "margin_retry",
    "scs_retry",
    "rate_descent",
    "bisection",
    "bisection_retry",
    "polish",
    "min_variance",
    "min_variance_rescaled",
    "min_variance_scs",
    "min_variance_descent",
}


@pytest.fixture(scope="session")
def objective_designs(paper_designs):
    """Designs of a paper case under an objective, with the default design next to it, keyed by (case, objective)."""
    cache = {}

    def get(case: str, objective: str):
        if (case, objective) not in cache:
            problem, _ = paper_designs(case)
            options = DesignOptions(objective=objective, noise=NOISE)
            problem = problem.with_options(options)
            cache[(case, objective)] = (problem, design(problem))
        return cache[(case, objective)]

    return get


@pytest.fixture(scope="module")
def hard_ring_designs():
    """Default designs of benchmarks/problems.hard_ring_problem, keyed by seed.

    The family test designs seeds 0..23 and reuses those the per-seed test designed.
    """
    cache = {}

    def get(seed: int):
        if seed not in cache:
            problem = hard_ring_problem(seed)
            cache[seed] = (problem, design(problem))
        return cache[seed]

    return get


def assert_certified(problem: Problem, result, rate_bound_required: bool = True) -> None:
    """Feasible, verified, and its certificate consistent with the gains.

    Without ``rate_bound_required``, a design whose Lyapunov matrix certifies no rate below 1 (the plain SDP's
    verified gains are accepted as they are) must say so and report no bound.
    """
    assert result.outcome is Outcome.FEASIBLE
    assert verify(problem, result.numeric_gains(problem)).passed
    S = error_matrix(problem, result.numeric_gains(problem))
    rho = spectral_radius(S)
    assert_allclose(result.performance.spectral_radius, rho, rtol=1e-9)
    if result.certificate.rate_bound is None and not rate_bound_required:
        assert "rate_bound is null" in result.message
    else:
        assert result.certificate.rate_bound is not None
        assert rho <= result.certificate.rate_bound < 1
    assert {row.program for row in result.history} <= PROGRAMS


# --- re-checked certificates -----------------------------------------------------------


def test_certified_rate_is_the_generalised_eigenvalue_bound():
    S = np.array([[0.5, 2.0], [0.0, 0.3]])
    # With Q = I the bound is ‖S‖₂; with Q from the Stein equation of S/μ it is at most μ.
    assert_allclose(certified_rate(S, np.eye(2)), np.linalg.norm(S, 2), rtol=1e-9)
    X = solve_discrete_lyapunov((S / 0.6).T, np.eye(2))
    rate = certified_rate(S, X)
    assert 0.5 <= rate <= 0.6 * (1 + 1e-9)
    lhs = S.T @ X @ S
    assert np.linalg.eigvalsh(rate**2 * X - lhs)[0] >= -1e-9 * np.linalg.norm(X)
    assert certified_rate(S, -np.eye(2)) is None


def two_node_problem(a: float = 1.2, noise=NOISE) -> Problem:
    options = DesignOptions(noise=noise) if noise is not None else None
    return Problem.build([[a]], [[[1.0]], [[0.5]]], [("1", "2"), ("2", "1")], options=options)


def test_a_lyapunov_matrix_that_proves_nothing_gives_null_bounds():
    problem = two_node_problem()
    # S = [[0.2, 0], [−3, 0.2]]: stable, and far from normal.
    gains = Gains(W=np.eye(2), L=(np.array([[-1.0]]), np.array([[-8.0]])), M=(np.array([[-3.0]]), np.zeros((1, 1))))
    S = error_matrix(problem, gains)
    assert_allclose(S, [[0.2, 0.0], [-3.0, 0.2]], atol=1e-12)
    bad_Q = np.diag([1e-6, 1.0])  # weighs the second error so that SᵀQS ⪯ λ²Q needs λ ≈ 3000
    proof, notes = certificate(problem, gains, bad_Q, "block_diagonal")
    assert certified_rate(S, bad_Q) >= 1
    assert proof.rate_bound is None and proof.mse_bound is None
    assert len(notes) == 2


@st.composite
def stable_designs(draw: st.DrawFn):
    """A random problem with noise and random gains whose S is stable, plus a random Q ≻ 0."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n, N = draw(st.integers(1, 3)), draw(st.integers(1, 3))
    A = rng.standard_normal((n, n))
    C = [rng.standard_normal((draw(st.integers(0, 2)), n)) for _ in range(N)]
    edges = [(str(i + 1), str((i + 1) % N + 1)) for i in range(N)] if N > 1 else []
    sigma_w = rng.standard_normal((n, n))
    noise = {
        "process": (sigma_w @ sigma_w.T).tolist(),
        "measurement": {str(i + 1): float(rng.uniform(0, 1)) for i in range(N)},
    }
    problem = Problem.build(A, C, edges, options=DesignOptions(noise=noise))
    L = tuple(rng.standard_normal((n, c.shape[0])) for c in problem.C)
    M = tuple(rng.standard_normal((n, n)) for _ in problem.edges)
    gains = Gains(W=np.eye(N), L=L, M=M)
    S = error_matrix(problem, gains)
    shrink = 0.95 / max(spectral_radius(S), 1e-3)
    if shrink < 1:  # scale every gain so that S = (I⊗A + LC − M̄) has ρ < 1: scale A as well
        problem = Problem.build(A * shrink, C, edges, options=DesignOptions(noise=noise))
        gains = Gains(W=gains.W, L=tuple(g * shrink for g in L), M=tuple(g * shrink for g in M))
    S = error_matrix(problem, gains)
    X = solve_discrete_lyapunov(S.T, np.eye(S.shape[0]))
    R = rng.standard_normal(S.shape)
    Q = draw(st.sampled_from([0.5, 1.0, 3.0])) * X + draw(st.sampled_from([0.0, 0.1, 10.0])) * R @ R.T
    return problem, gains, Q


def test_mse_bound_of_any_q_is_never_below_the_exact_mse():
    """A claimed MSE bound is never below the exact MSE of the same gains, and is exact for the Stein solution."""
    checked = {"any Q": 0, "Stein Q": 0}  # examples whose bound existed and was compared with the exact MSE

    @settings(max_examples=60, deadline=None)
    @given(stable_designs())
    def check(design_case):
        problem, gains, Q = design_case
        S = error_matrix(problem, gains)
        covariance = steady_state_covariance(S, noise_covariance(problem, gains))
        exact = float(np.trace(covariance))
        bound = mse_bound(problem, gains, Q)
        if bound is not None:  # None: this Q proves no bound (Q − SᵀQS is not positive definite), and none is claimed
            assert bound >= exact * (1 - 1e-9)
            checked["any Q"] += 1
        # Q = X (the Stein solution) makes the bound exact: the derivation loses nothing there.
        X = solve_discrete_lyapunov(S.T, np.eye(S.shape[0]))
        tight = mse_bound(problem, gains, X)
        if tight is not None:
            assert_allclose(tight, exact, rtol=1e-6)
            checked["Stein Q"] += 1

    check()
    assert checked["any Q"] > 0 and checked["Stein Q"] > 0, checked


def test_min_variance_bound_is_above_the_exact_mse_on_random_problems():
    """A min-variance design reports its exact MSE, and any MSE bound it certifies is above that MSE."""
    checked = {"designs": 0, "bounds": 0}  # feasible designs whose MSE was recomputed; of them, those with a bound

    @settings(max_examples=8, deadline=None)
    @given(st.integers(0, 2**32 - 1))
    @example(0)  # a seed that designs feasibly with a bound, so that both checks always run at least once
    def check(seed):
        rng = np.random.default_rng(seed)
        n, N = 2, 3
        A = rng.uniform(-1.5, 1.5) * np.eye(n) + 0.5 * rng.standard_normal((n, n))
        C = [rng.standard_normal((1, n)) for _ in range(N)]
        edges = [(str(i + 1), str((i + 1) % N + 1)) for i in range(N)]
        problem = Problem.build(A, C, edges, options=DesignOptions(objective="min_variance", noise=NOISE))
        result = design(problem)
        if result.outcome is not Outcome.FEASIBLE:
            assert result.outcome in (Outcome.LMI_INFEASIBLE, Outcome.NOT_DETECTABLE)
            return
        exact = sum(result.performance.steady_state_mse.values())
        gains = result.numeric_gains(problem)
        S = error_matrix(problem, gains)
        assert_allclose(exact, np.trace(steady_state_covariance(S, noise_covariance(problem, gains))))
        checked["designs"] += 1
        if result.certificate.mse_bound is not None:
            assert result.certificate.mse_bound >= exact * (1 - 1e-9)
            checked["bounds"] += 1

    check()
    assert checked["designs"] > 0 and checked["bounds"] > 0, checked


# --- performance figures -----------------------------------------------------------------


def test_settling_steps_and_peak_gain_by_brute_force():
    S = np.array([[0.5, 10.0], [0.0, 0.5]])
    norms = [np.linalg.norm(np.linalg.matrix_power(S, t), 2) for t in range(200)]
    settling = next(t for t, value in enumerate(norms) if value <= 0.01)
    assert transient(S) == (settling, pytest.approx(max(norms)))
    assert transient(np.array([[0.999]]), horizon=50)[0] is None


def test_large_transient_by_lanczos_matches_the_dense_norms():
    """Above LARGE states the norms come from warm-started Lanczos: the same figures as dense 2-norms."""
    rng = np.random.default_rng(3)
    n, N = 10, 32  # a ring of blocks, 320 states: ρ(S) = 0.90, and the coupling makes ‖Sᵗ‖₂ peak at 1.78
    S = np.zeros((n * N, n * N))
    for i in range(N):
        j = (i + 1) % N
        S[i * n : (i + 1) * n, i * n : (i + 1) * n] = 0.7 * np.linalg.qr(rng.standard_normal((n, n)))[0]
        S[i * n : (i + 1) * n, j * n : (j + 1) * n] = 0.15 * rng.standard_normal((n, n))
    assert S.shape[0] > LARGE
    power, norms = np.eye(n * N), [1.0]
    while norms[-1] > 0.01:
        power = S @ power
        norms.append(np.linalg.norm(power, 2))
    settling, peak = transient(S)
    assert settling == len(norms) - 1
    assert peak == pytest.approx(max(norms), rel=1e-12) and peak > 1


def test_rate_floor_is_the_fastest_unobservable_mode():
    A = np.diag([1.5, 0.7, -0.2])
    observed = Problem.build(A, [[[1.0, 0, 0]], [[0, 0, 1.0]]])
    assert rate_floor(observed) == pytest.approx(0.7)
    assert rate_floor(Problem.build(A, [np.eye(3)])) == 0.0


def test_centralized_kalman_mse_is_the_predictor_of_all_sensors():
    problem = two_node_problem()
    gains = Gains(W=np.eye(2), L=(np.array([[-1.0]]), np.array([[-0.5]])), M=(np.zeros((1, 1)), np.zeros((1, 1))))
    figures = performance(problem, gains)
    predictor = steady_state_predictor(problem.A, problem.stacked_C(), problem.noise.process, 0.1 * np.eye(2))
    assert figures.centralized_kalman_mse == {"1": pytest.approx(predictor.mse), "2": pytest.approx(predictor.mse)}
    # A distributed observer never beats the centralised predictor.
    assert all(value >= predictor.mse * (1 - 1e-9) for value in figures.steady_state_mse.values())


# --- the paper's cases --------------------------------------------------------------------


@pytest.mark.parametrize("case", ["gb", "ga_c4prime", pytest.param("ga", marks=pytest.mark.slow)])
def test_fastest_certifies_a_much_faster_observer(paper_designs, objective_designs, case):
    _, default = paper_designs(case)
    problem, result = objective_designs(case, "fastest")
    assert_certified(problem, result)
    # Every paper case admits ρ(S) = 0; the rate descent halves λ each solve and certifies far below 0.1.
    assert result.certificate.rate_bound < 0.1
    assert result.performance.spectral_radius < 0.1 * default.verification.spectral_radius
    assert any(row.program == "rate_descent" for row in result.history)


def test_default_design_reports_its_certificate(paper_designs):
    problem, result = paper_designs("gb")
    assert_certified(problem, result)
    assert result.certificate.lyapunov == "block_diagonal"
    assert result.performance.rate_floor == 0.0
    assert result.performance.steady_state_mse is None


@pytest.mark.parametrize("case", ["gb", "ga_c4prime"])
def test_min_variance_is_no_worse_than_the_default_design_and_its_bound_holds(paper_designs, objective_designs, case):
    problem, result = objective_designs(case, "min_variance")
    assert_certified(problem, result)
    _, default = paper_designs(case)
    default_mse = performance(problem, default.numeric_gains(problem)).steady_state_mse
    mse = result.performance.steady_state_mse
    assert sum(mse.values()) <= sum(default_mse.values()) * (1 + 1e-9)
    if result.certificate.mse_bound is not None:
        assert result.certificate.mse_bound >= sum(mse.values()) * (1 - 1e-9)


def test_required_rate_is_certified(paper_designs):
    problem, _ = paper_designs("gb")
    result = design(problem, DesignOptions(rate=0.5))
    assert_certified(problem, result)
    assert result.certificate.rate_bound <= 0.5


def test_an_unreachable_rate_ends_not_found_with_the_best_certified_rate():
    problem = two_node_problem(noise=None)
    result = design(problem, DesignOptions(rate=0.3))
    # Two scalar nodes that both see x: deadbeat gains exist, so 0.3 is reachable.
    assert_certified(problem, result)
    # A plant mode no node sees bounds every observer's rate from below.
    hidden = Problem.build(np.diag([1.2, 0.8]), [[[1.0, 0.0]], [[1.0, 0.0]]], [("1", "2"), ("2", "1")])
    result = design(hidden, DesignOptions(rate=0.5))
    assert result.outcome in (Outcome.NOT_FOUND, Outcome.LMI_INFEASIBLE)
    assert result.gains is None
    if result.outcome is Outcome.NOT_FOUND:
        assert "best rate certified is λ = " in result.message
        best = float(re.search(r"best rate certified is λ = ([0-9.e+-]+)", result.message)[1])
        assert best >= 0.8
        # the rate floor 0.8 is above the rate: then, and only then, the message sends the user to the sensors
        assert "the rate floor is 0.8" in result.message and "add a sensor" in result.message


def test_a_required_rate_gets_the_rate_descent_whatever_the_objective(paper_designs):
    """On G_b the robust start's feasibility programs certify no better than λ = 0.156; fastest's rate descent
    certifies 0.05, and the default objective with options.rate = 0.05 now runs it before giving up."""
    problem, _ = paper_designs("gb")
    result = design(problem, DesignOptions(rate=0.05))
    assert_certified(problem, result)
    # rate_bound is certified_rate(S, Q) recomputed from the returned gains and the design's Q
    assert result.certificate.rate_bound <= 0.05 and result.verification.passed
    assert "rate_descent" in [row.program for row in result.history]
    assert "rate descent" in result.message


def test_objectives_need_the_block_diagonal_programs():
    problem = two_node_problem(noise=None)
    with pytest.raises(ProblemError) as raised:
        design(problem, DesignOptions(objective="fastest", lyapunov="full"))
    assert raised.value.errors[0].field == "options.lyapunov"


# --- robustness: problems solvable by construction --------------------------------------------


# The robust start's rungs in the order it tries them (ROBUST_START of dse_engine/synthesis/ladder.py), then
# Algorithm 1's LMI start and CCL steps; a rung may run more than once (continuation steps, CCL iterations).
LADDER = ("block_diagonal", "rate_retry", "continuation", "margin_retry", "scs_retry", "lmi_start", "ccl")
ROBUST_START = LADDER[:5]


@pytest.mark.parametrize("seed", [5, 13])  # rings on which the plain SDP has failed (status 'error') with Clarabel
def test_hard_rings_end_feasible_with_verified_gains_whatever_the_plain_sdp_returns(hard_ring_designs, seed):
    """The design ladder solves these hard rings with gains verified from scratch, its history naming each rung run."""
    problem, result = hard_ring_designs(seed)
    assert_certified(problem, result, rate_bound_required=result.history[0].solver_status not in USABLE_STATUSES)
    check = verify(problem, result.numeric_gains(problem))  # from the gains alone: ρ(S) < 1, a Stein certificate
    assert check.passed and check.spectral_radius < 1
    assert check.lyapunov_min_eigenvalue > 0
    assert check.lyapunov_decrease >= MIN_DECREASE and check.lyapunov_decrease > check.lyapunov_rounding_bound
    programs = [row.program for row in result.history]
    assert programs[0] == "block_diagonal"  # the plain SDP is always the first rung, whatever it returns
    assert set(programs) <= set(LADDER) and programs == sorted(programs, key=LADDER.index)  # the rungs, in order
    robust = [program for program in programs if program in ROBUST_START]
    if "lmi_start" in programs:  # no rung of the robust start verified: Algorithm 1 from the LMI took over
        assert result.start == "lmi" and "no block-diagonal start" in result.message
    elif robust == ["block_diagonal"]:  # the plain SDP's own gains verified: Algorithm 1 starts there, complementary
        assert result.start == "block_diagonal" and "at the block-diagonal start" in result.message
        assert " after " not in result.message
    else:  # the message names the rung after which verified gains were found
        assert result.start == "block_diagonal" and f"after {robust[-1].replace('_', ' ')}" in result.message
    if result.history[0].solver_status not in USABLE_STATUSES:  # a failed plain SDP is never the answer
        assert robust != ["block_diagonal"]


@pytest.mark.slow
def test_the_hard_ring_family_is_solved(hard_ring_designs):
    failed = [seed for seed in range(24) if not hard_ring_designs(seed)[1].feasible]
    assert failed == []


def test_rate_program_in_rescaled_coordinates_keeps_its_certificate(paper_designs):
    problem, _ = paper_designs("ga_c4prime")
    rng = np.random.default_rng(1)
    scalings = [np.diag(rng.uniform(0.5, 2.0, 5)) for _ in range(5)]  # a different T_i at every node
    program = BlockProgram(problem, scalings=scalings, plant_scaled=True)
    report = program.solve(rate=0.6)
    assert report.usable
    point = program.iterate()
    S = error_matrix(problem, point.gains)
    assert certified_rate(S, point.Q) <= 0.6 * 1.01  # to the solver's accuracy
    assert_allclose(point.Q, block_diag(*[point.Q[5 * i : 5 * i + 5, 5 * i : 5 * i + 5] for i in range(5)]))


def test_polish_never_returns_worse_gains_and_its_certificate_holds(objective_designs):
    problem, result = objective_designs("ga_c4prime", "fastest")
    before = spectral_radius(error_matrix(problem, result.numeric_gains(problem)))
    polished = polish(problem, result.numeric_gains(problem), rounds=2)
    S = error_matrix(problem, polished)
    assert spectral_radius(S) <= before
    Q = full_certificate(S)
    assert Q is not None and spectral_radius(S) <= certified_rate(S, Q) < 1


def test_min_variance_with_a_required_rate_certifies_both(paper_designs):
    problem, _ = paper_designs("ga_c4prime")
    problem = problem.with_options(DesignOptions(objective="min_variance", noise=NOISE, rate=0.5))
    result = design(problem)
    assert_certified(problem, result)
    assert result.certificate.rate_bound <= 0.5
    assert result.performance.steady_state_mse is not None


@pytest.mark.slow
def test_a_ring_of_ten_nodes_with_ten_states_designs_with_default_options():
    problem = ring_problem(10, 10)
    result = design(problem)
    assert_certified(problem, result)
    assert result.certificate.lyapunov == "factor_width"  # N·n_x = 100: the scalable rung comes first


# --- fastest is never slower than the default design ------------------------------------------------------------


def stiff_sampled_plant() -> Problem:
    """A stiff plant sampled fast (h·max|λ(A_c)| = 0.3): its slow modes sit at 1 and 0.9999 after sampling."""
    h = 0.1
    A = expm(np.diag([0.0, -0.001, -3.0]) * h)
    C = [[[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]]]
    return Problem.build(A, C, [("1", "2"), ("2", "3"), ("3", "1")], node_ids=["1", "2", "3"])


@pytest.mark.parametrize("case", ["gb", "ga_c4prime", "ga", "stiff", "hard_ring_5"])
def test_fastest_is_never_slower_than_the_default_design(paper_designs, case):
    """The plain block-diagonal SDP (the default design's first rung) is one of fastest's candidates."""
    if case == "stiff":
        problem, default = stiff_sampled_plant(), None
    elif case == "hard_ring_5":
        problem, default = hard_ring_problem(5), None
    else:
        problem, default = paper_designs(case)
    default = default or design(problem)
    fastest = design(problem.with_options(DesignOptions(objective="fastest")))
    assert default.feasible and fastest.feasible
    assert fastest.history[0].program == "block_diagonal"
    assert fastest.verification.spectral_radius <= default.verification.spectral_radius * (1 + 1e-9)
    assert_certified(problem, fastest, rate_bound_required=False)


def test_fastest_returns_the_default_design_when_nothing_faster_verifies(paper_designs, monkeypatch):
    """Every rate program made to fail: the plain SDP's verified gains are the answer, and it says so."""
    problem, default = paper_designs("gb")
    solve = BlockProgram.solve

    def rate_programs_fail(program: BlockProgram, *args, **kwargs):
        if program.blocks.scale != 1.0:  # the rate programs are scaled by ρ(A) = 10; the plain SDP is not
            return SolveReport("error", None, 0.0, "made to fail")
        return solve(program, *args, **kwargs)

    monkeypatch.setattr(BlockProgram, "solve", rate_programs_fail)
    fastest = design(problem.with_options(DesignOptions(objective="fastest")))
    assert fastest.feasible and "the default design's" in fastest.message
    assert fastest.verification.spectral_radius == pytest.approx(default.verification.spectral_radius, rel=1e-12)
    assert [row.program for row in fastest.history][:3] == ["block_diagonal", "rate_descent", "rate_retry"]


def test_fastest_falls_back_on_the_bisection_when_the_rate_descent_certifies_nothing(paper_designs, monkeypatch):
    """The margin program made to fail: the robust start seeds the bisection, whose design is certified."""
    problem, default = paper_designs("gb")
    solve = BlockProgram.solve

    def margin_programs_fail(program: BlockProgram, *args, **kwargs):
        if program.goal == "margin":
            return SolveReport("error", None, 0.0, "made to fail")
        return solve(program, *args, **kwargs)

    monkeypatch.setattr(BlockProgram, "solve", margin_programs_fail)
    fastest = design(problem.with_options(DesignOptions(objective="fastest")))
    programs = [row.program for row in fastest.history]
    assert programs[:3] == ["block_diagonal", "rate_descent", "rate_retry"] and "bisection" in programs
    assert_certified(problem, fastest)
    assert fastest.verification.spectral_radius < 0.5 * default.verification.spectral_radius


def sampled_rotation_plant(nodes: int) -> Problem:
    """A continuous plant sampled fast (h = 0.1, h·max|λ(A_c)| = 0.3) on a ring: a slow rotation and an integrator
    that land on the unit circle after sampling, each node measuring one modal coordinate of them, and a fast
    mode (−3) that no sensor sees, so that the rate floor e^(−0.3) is what the best observer can reach."""
    w = 0.9
    modes = block_diag(np.array([[0.0, w], [-w, 0.0]]), [[0.0]], [[-3.0]])
    V = np.eye(4) + 0.5 * np.array([[0, 1, 0, 0.4], [0.2, 0, 1, 0], [0, 0.3, 0, 1], [0.5, 0, 0.2, 0]])
    V_inv = np.linalg.inv(V)
    A = expm(V @ modes @ V_inv * 0.1)
    C = [V_inv[[i % 3]] for i in range(nodes)]
    ids = [str(i + 1) for i in range(nodes)]
    return Problem.build(A, C, [(ids[i], ids[(i + 1) % nodes]) for i in range(nodes)], node_ids=ids)


@pytest.mark.parametrize("nodes", [3, 4])
def test_fastest_reaches_the_rate_floor_of_a_finely_sampled_plant(nodes):
    """Sampled fast, every slow mode sits on the unit circle: the certified rate still comes down to within 2 % of
    the floor (the bisection's bracket), far below the default design's ρ(S)."""
    problem = sampled_rotation_plant(nodes)
    floor = rate_floor(problem)
    assert floor == pytest.approx(np.exp(-0.3), rel=1e-9)
    default = design(problem)
    fastest = design(problem.with_options(DesignOptions(objective="fastest")))
    assert default.feasible and fastest.feasible
    assert_certified(problem, fastest)
    assert fastest.certificate.rate_bound <= floor * 1.03
    assert fastest.verification.spectral_radius < default.verification.spectral_radius - 0.05
