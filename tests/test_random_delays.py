"""Random delays: the second-moment analysis against the fixed delays, each step's delayed error system and
Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from test_delays import NOISE, _ring

from dse_engine import DesignOptions, StochasticOptions, design, paper_problem, plan, simulate_stochastic
from dse_engine.checks.delays import delay_figures, delayed_error_system
from dse_engine.checks.information_floor import information_floor_mse
from dse_engine.checks.random_delays import MAX_RANDOM_DELAY_STATES, late_changes, random_delay_figures
from dse_engine.errors import ProblemError
from dse_engine.simulation.delayed import RandomDelayRecursion
from dse_engine.simulation.draws import Draws
from dse_engine.simulation.montecarlo import monte_carlo


def _one_hot(d: int, depth: int) -> list[float]:
    law = [0.0] * (depth + 1)
    law[d] = 1.0
    return law


@pytest.mark.parametrize("delays", [(1, 0, 2, 0, 1), (2, 2, 2, 2, 2), (0, 0, 0, 0, 0)])
def test_a_law_with_one_delay_is_the_deterministic_delayed_system(delays):
    """ρ(T) = ρ(Z)² and the same exact MSE, whatever depth the state is held at."""
    problem, gains = _ring(2)
    depth = 3
    figures = random_delay_figures(problem, gains, [_one_hot(d, depth) for d in delays])
    deterministic = delay_figures(problem, gains, delays)
    assert figures.stable == deterministic.stable
    assert figures.mean_square_radius == pytest.approx(deterministic.spectral_radius**2, rel=1e-9)
    assert_allclose(figures.node_mse, deterministic.node_mse, rtol=1e-9)


def test_each_step_of_random_delays_is_the_delayed_system_of_that_steps_delays():
    """Z_0 + Σ_k E_k(δ_k) is the delayed error system of the delays δ, at the common depth."""
    problem, gains = _ring(1)
    laws = [[0.5, 0.3, 0.2], [0.2, 0.8], [0.4, 0.1, 0.5], [1.0], [0.1, 0.2, 0.7]]
    punctual, changes = late_changes(problem, gains, laws)
    rng = np.random.default_rng(0)
    for _ in range(5):
        delays = [int(rng.integers(len(law))) for law in laws]
        summed = punctual.transition + sum(change[d] for change, d in zip(changes, delays, strict=True))
        assert_allclose(summed, delayed_error_system(problem, gains, delays, 2).transition, atol=1e-12)


def test_random_delays_cost_more_than_no_delay_and_less_than_the_longest_every_step():
    problem, gains = _ring(2)
    edges = len(problem.edges)
    mse = random_delay_figures(problem, gains, [[0.5, 0.3, 0.2]] * edges).steady_state_mse
    punctual = delay_figures(problem, gains, [0] * edges).steady_state_mse
    late = delay_figures(problem, gains, [2] * edges).steady_state_mse
    assert punctual < mse < late


@pytest.mark.parametrize("law", [[0.5, 0.3, 0.2], [0.6, 0.0, 0.0, 0.4]])  # up to 2 and 3 steps
def test_the_exact_mse_under_random_delays_agrees_with_monte_carlo(law):
    problem, gains = _ring(2)
    laws = [law] * len(problem.edges)
    figures = random_delay_figures(problem, gains, laws)
    assert figures.stable, figures.note
    recursion = RandomDelayRecursion(problem, gains, laws, seed=len(law))
    runs, steps = 10_000, 300
    draws = Draws(problem.noise, np.zeros(len(problem.edges)), runs, steps, seed=7, width=recursion.states)
    e0 = np.zeros((runs, problem.stacked_states))
    stats = monte_carlo(recursion.advance, recursion.start(e0), np.zeros((runs, problem.n_nodes)), draws, np.inf)
    assert_allclose(stats.steady_state_mse, figures.node_mse, rtol=0.05)


def test_on_g_b_random_delays_of_up_to_two_steps_keep_the_default_design_stable_and_three_do_not():
    """G_b's default design is stable with every message 1 or 2 steps late and not at 3 (ρ(Z) 1.42): a law
    that puts weight on 3 steps loses it only if that weight is large."""
    problem = paper_problem("gb").with_options(DesignOptions(noise=NOISE))
    gains = design(problem).numeric_gains(problem)
    edges = len(problem.edges)
    up_to_two = random_delay_figures(problem, gains, [[0.4, 0.3, 0.3]] * edges)
    mostly_three = random_delay_figures(problem, gains, [[0.05, 0.05, 0.1, 0.8]] * edges)
    assert up_to_two.stable and up_to_two.steady_state_mse > delay_figures(problem, gains, [0] * edges).steady_state_mse
    assert not mostly_three.stable and mostly_three.note is not None


def test_the_depth_must_hold_the_largest_delay():
    problem, gains = _ring(0)
    with pytest.raises(ValueError, match="below the largest delay"):
        delayed_error_system(problem, gains, [2, 0, 0, 0, 0], depth=1)


def test_above_the_size_of_the_analysis_the_figures_say_why_and_the_simulation_still_runs():
    problem, gains = _ring(5, states=10, radius=0.95)
    laws = [[0.5, 0.2, 0.1, 0.1, 0.1]] * len(problem.edges)
    figures = random_delay_figures(problem, gains, laws)
    assert figures.augmented_states == 240 and figures.node_mse is None
    assert f"computed up to {MAX_RANDOM_DELAY_STATES}" in figures.note
    options = StochasticOptions(runs=10, link_delay={"model": "random", "probabilities": laws[0]})
    result = simulate_stochastic(problem, gains, 20, options)
    assert set(result.exact_steady_state_mse.values()) == {None} and len(result.steady_state_mse) == problem.n_nodes
    assert f"computed up to {MAX_RANDOM_DELAY_STATES}" in result.precision_note


MOSTLY_THREE_LATE = {"model": "random", "probabilities": [0.2, 0.0, 0.0, 0.8]}


@pytest.fixture(scope="module")
def designed_for_random_delays():
    """The small ring's designs for messages on time (20 %) or 3 steps late (80 %), feasible and min_variance."""
    problem, _ = _ring(2)
    delayed = problem.with_options(DesignOptions(noise=NOISE, link_delay=MOSTLY_THREE_LATE))
    results = {
        objective: design(delayed.with_options(delayed.options.model_copy(update={"objective": objective})))
        for objective in ("feasible", "min_variance")
    }
    return delayed, results


def test_a_design_for_random_delays_is_proven_mean_square_stable_where_the_default_design_is_not(
    designed_for_random_delays,
):
    problem, results = designed_for_random_delays
    laws = problem.random_delays
    default = design(problem.with_options(DesignOptions(noise=NOISE))).numeric_gains(problem)
    assert not random_delay_figures(problem, default, laws).stable
    result = results["feasible"]
    assert result.outcome == "feasible" and result.verification.passed, result.message
    figures = random_delay_figures(problem, result.numeric_gains(problem), laws)  # re-checked from the gains
    assert figures.stable
    performance = result.performance
    assert performance.mean_square_spectral_radius == pytest.approx(figures.mean_square_radius, rel=1e-9)
    assert performance.spectral_radius == pytest.approx(figures.mean_square_radius**0.5, rel=1e-9)
    assert list(performance.steady_state_mse.values()) == pytest.approx(figures.node_mse, rel=1e-9)
    assert performance.link_delay_probabilities == {key: [0.2, 0.0, 0.0, 0.8] for key in performance.link_delay}
    assert set(performance.link_delay.values()) == {3} and performance.delayed_states == figures.augmented_states
    assert [row.program for row in result.history].count("random_delay_check") >= 2


def test_min_variance_for_random_delays_lowers_the_exact_mse_and_stays_above_its_floor(designed_for_random_delays):
    problem, results = designed_for_random_delays
    feasible, lowest = results["feasible"].performance, results["min_variance"].performance
    assert sum(lowest.steady_state_mse.values()) < sum(feasible.steady_state_mse.values())
    floor = lowest.information_floor_mse  # each edge at its shortest delay, here on time
    assert floor == pytest.approx(information_floor_mse(problem), rel=1e-12)
    assert all(lowest.steady_state_mse[node] >= floor[node] * (1 - 1e-9) for node in floor)


def test_the_plan_says_what_a_design_for_random_delays_runs(designed_for_random_delays):
    problem, _ = designed_for_random_delays
    assert "candidates for the random delays" in plan(problem).to_text()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"link_delay": {"model": "random", "probabilities": [0.5] + [0.0] * 19 + [0.5]}}, "verified up to 128"),
        ({"link_delay": MOSTLY_THREE_LATE, "link_loss": 0.01}, "cannot be combined with options.link_loss"),
    ],
)
def test_random_delays_that_no_design_could_verify_are_refused_by_name(options, message):
    problem, _ = _ring(0)
    with pytest.raises(ProblemError) as raised:
        problem.with_options(DesignOptions(noise=NOISE, **options))
    assert [(error.field, message in error.message) for error in raised.value.errors] == [("options.link_delay", True)]
