"""objective min_variance under bursty (Gilbert–Elliott) loss: the descent on the exact MSE of the Markov jump
error system (dse_engine.synthesis.markov_descent).

Its gradient is checked against central differences of the exact MSE, the design's gains by the exact Markov
test and figures recomputed here from the returned gains (dse_engine.checks.evaluation).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dse_engine import design
from dse_engine.checks.evaluation import Evaluation
from dse_engine.model.options import DesignOptions, NoiseSpec
from dse_engine.synthesis.descent import relative_gradient_norm
from dse_engine.synthesis.footprint import MB
from dse_engine.synthesis.ladder import plan
from dse_engine.synthesis.markov_descent import MSE_SEARCH, RADIUS_SEARCH, MarkovGains, descend_markov_mse

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import unstable_ring_problem

BURSTY = {"model": "gilbert_elliott", "p_fail": 0.03, "p_recover": 0.3}  # mean loss 1/11, bursts of 3.3
NOISE = NoiseSpec(process=0.1, measurement=0.1)  # where the descent ends at a gradient zero (module docstring)


def ring(link_loss, objective: str = "feasible", noise: NoiseSpec = NOISE):
    """The unstable 3-node directed ring of tests/test_markov_loss.py (N·n_x = 6, 3 edges)."""
    return unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(noise=noise, link_loss=link_loss, objective=objective))


def exact_mse(problem, gains) -> float:
    """The exact bursty MSE of the gains, as the result reports it."""
    mse, reason = Evaluation(problem, gains).lossy_mse()
    assert reason is None
    return float(np.sum(mse))


@pytest.fixture(scope="module")
def designs():
    """The feasible and the min_variance design under the bursty loss."""
    feasible, best = ring(BURSTY), ring(BURSTY, "min_variance")
    return (feasible, design(feasible)), (best, design(best))


@pytest.mark.parametrize(
    "link_loss",
    [BURSTY, {"1->2": BURSTY, "2->3": 0.05}],
    ids=["every edge bursty", "bursty, independent and lossless edges"],
)
def test_the_gradients_of_the_exact_bursty_mse_and_markov_radius_are_central_differences(designs, link_loss):
    (feasible, result), _ = designs
    problem = ring(link_loss, noise=NoiseSpec(process=0.01, measurement=0.1))
    gains = result.numeric_gains(feasible)
    structure = MarkovGains(problem, gains.W, problem.link_chains, problem.noise)
    theta = structure.vector.pack(gains)
    assert structure.mse_and_gradient(theta)[0] == pytest.approx(exact_mse(problem, gains), rel=1e-10)
    assert structure.radius_and_gradient(theta)[0] == pytest.approx(
        Evaluation(problem, gains).markov().radius().value, rel=1e-10
    )
    rng = np.random.default_rng(0)
    for function in (structure.mse_and_gradient, structure.radius_and_gradient):
        gradient = function(theta)[1]
        for _ in range(3):
            direction = rng.standard_normal(theta.size)
            h = 1e-6 * np.linalg.norm(theta) / np.linalg.norm(direction)
            up, down = (function(theta + s * h * direction)[0] for s in (1, -1))
            difference = (up - down) / (2 * h)
            assert abs(gradient @ direction - difference) <= 1e-5 * abs(difference)


def test_min_variance_under_bursty_loss_lowers_the_exact_mse_to_a_gradient_zero(designs):
    (feasible, feasible_result), (problem, result) = designs
    assert result.outcome == "feasible", result.message
    gains = result.numeric_gains(problem)
    markov = Evaluation(problem, gains).markov()
    assert markov.radius().value < 1  # mean-square stable by the exact Markov test
    mse = exact_mse(problem, gains)
    assert sum(result.performance.lossy_steady_state_mse.values()) == pytest.approx(mse, rel=1e-9)
    feasible_mse = exact_mse(feasible, feasible_result.numeric_gains(feasible))
    assert mse <= 0.85 * feasible_mse  # measured 1.9485 against 2.3747
    (row,) = [row for row in result.history if row.program == "min_variance_descent"]
    assert row.objective == pytest.approx(mse, rel=1e-9) and row.note.endswith("; kept")
    assert "then descended to a local optimum of BFGS on the exact bursty MSE" in result.message
    # stationarity: the relative gradient norm of the exact MSE at the returned gains, against the feasible design's
    structure = MarkovGains(problem, gains.W, problem.link_chains, problem.noise)
    theta = structure.vector.pack(gains)
    final = relative_gradient_norm(theta, *structure.mse_and_gradient(theta))
    start = feasible_result.numeric_gains(feasible)
    theta = structure.vector.pack(start)
    assert final <= 1e-5 and final <= 1e-4 * relative_gradient_norm(theta, *structure.mse_and_gradient(theta))


def test_independent_loss_as_memoryless_chains_is_designed_as_independent_loss():
    """a = p, b = 1 − p is loss without memory: min_variance takes the independent-loss path (no Markov modes, no
    bursty descent) and returns the same MSE as options.link_loss = p; the Markov objective without modes is the
    exact independent-loss MSE."""
    p = 0.1
    chain = {"model": "gilbert_elliott", "p_fail": p, "p_recover": 1 - p}
    as_chain, independent = ring(chain, "min_variance"), ring(p, "min_variance")
    assert not as_chain.bursty_loss
    gains = [design(problem).numeric_gains(problem) for problem in (as_chain, independent)]
    mses = [exact_mse(as_chain, gains[0]), exact_mse(independent, gains[1])]
    assert mses[0] == pytest.approx(mses[1], rel=1e-6)
    gains = gains[1]
    structure = MarkovGains(as_chain, gains.W, as_chain.link_chains, as_chain.noise)
    assert structure.mse_and_gradient(structure.vector.pack(gains))[0] == pytest.approx(mses[1], rel=1e-10)


def test_gains_not_mean_square_stable_are_first_stabilised():
    """a = 0.5, b = 0.3 on every edge (mean loss 0.625): the lossless default design is not mean-square stable
    there; the descent first lowers ρ of the Markov second-moment map below 1, then the exact MSE."""
    problem = ring({"model": "gilbert_elliott", "p_fail": 0.5, "p_recover": 0.3})
    lossless = ring(None)
    start = design(lossless).numeric_gains(lossless)
    assert Evaluation(problem, start).markov().radius().value > 1
    found = descend_markov_mse(problem, start, iterations=100, evaluations=1000)
    assert [name for name, _ in found.searches] == [RADIUS_SEARCH, MSE_SEARCH]
    assert Evaluation(problem, found.gains).markov().radius().value < 1
    mse_report = found.searches[1][1]
    assert np.isfinite(exact_mse(problem, found.gains)) and mse_report.value <= mse_report.start_value
    assert exact_mse(problem, found.gains) == pytest.approx(mse_report.value, rel=1e-9)


def test_the_descent_budget_falls_with_the_markov_map_and_stops_at_its_cap():
    """5 bursty edges on a 5-node ring (32 modes of N·n_x = 10: 1760 unknowns): ⌊3·10⁸/1760²⌋ = 96 evaluations,
    and the footprint counts the formed map; the sixth edge bursty too (3520 unknowns): no descent is planned."""
    five = {f"{a}->{b}": BURSTY for a, b in (("1", "2"), ("2", "3"), ("3", "4"), ("4", "5"), ("5", "1"))}
    options = DesignOptions(noise=NOISE, link_loss=five, objective="min_variance")
    rung = plan(unstable_ring_problem(0, 5, 2, 1.18, options)).rungs[-1]
    assert rung.program == "min_variance_descent" and rung.settings["evaluations"] == 96
    assert rung.footprint.memory_mb * MB >= 2 * 1760**2 * 8  # the map and its LU factors
    every = unstable_ring_problem(0, 5, 2, 1.18, DesignOptions(noise=NOISE, link_loss=BURSTY, objective="min_variance"))
    assert "min_variance_descent" not in [rung.program for rung in plan(every).rungs]
