"""The mode-coupled program of bursty loss: gains the exact Markov test proves mean-square stable where the designs
for independent loss give none.

Every verdict is the exact test's (the second-moment map of the Markov jump error system, and for the design's
gains the dense textbook jump system of tests/test_markov_loss.py too), never the program's own feasibility.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from dse_engine import design, plan
from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.verification import verify
from dse_engine.model.options import DesignOptions
from dse_engine.synthesis import footprint
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.ladder import MARKOV_MAX_ENTRIES, MARKOV_MAX_MODE_EDGES, Program
from dse_engine.synthesis.markov_program import MarkovProgram

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import unstable_ring_problem
from test_markov_loss import NOISE, brute_force

# Long bursts on every edge of an unstable 3-node ring (λ = ±1.18 unseen by two nodes): mean loss 0.1/0.39 ≈ 26 %,
# mean burst 3.4 steps; a node whose in-edge stays bad grows by (1 − b)·λ² = 0.9886 a step, just below the floor.
BURSTY = {"model": "gilbert_elliott", "p_fail": 0.1, "p_recover": 0.29}


def markov_radius(problem, gains) -> float:
    return Evaluation(problem, gains).mean_square_radius


@pytest.fixture(scope="module")
def bursty_ring():
    problem = unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(link_loss=BURSTY, noise=NOISE))
    return problem, design(problem)


def test_the_mode_coupled_program_gives_markov_stable_gains_where_the_designs_for_independent_loss_do_not(
    bursty_ring,
):
    problem, result = bursty_ring
    mean_loss = BlockProgram(problem)  # the lossy program at each edge's mean loss
    assert mean_loss.solve().usable
    assert markov_radius(problem, mean_loss.iterate().gains) > 1
    default = design(problem.with_options(DesignOptions(noise=NOISE))).numeric_gains(problem)
    assert markov_radius(problem, default) > 1

    assert result.outcome == "feasible", result.message
    assert [row.program for row in result.history][-1] == Program.MARKOV_PROGRAM
    assert "mode-coupled LMI" in result.message
    gains = result.numeric_gains(problem)
    radius = markov_radius(problem, gains)
    assert radius < 1 and result.performance.mean_square_spectral_radius == pytest.approx(radius)
    dense, _ = brute_force(problem, result, problem.link_chains)  # the textbook jump system, every edge a mode
    assert dense == pytest.approx(radius, rel=1e-9) and dense < 1
    assert verify(problem, gains).passed  # and stable without loss


def test_the_plan_says_the_mode_coupled_program_runs_for_bursty_loss_only(bursty_ring):
    problem, _ = bursty_ring
    rung = plan(problem).rungs[-1]
    assert rung.program is Program.MARKOV_PROGRAM and rung.skipped is None
    assert "8 loss modes" in rung.reason and "exact Markov test" in rung.reason
    independent = problem.with_options(DesignOptions(link_loss=0.2))
    assert not plan(independent).has(Program.MARKOV_PROGRAM)


def test_independent_loss_as_a_chain_makes_the_program_the_independent_loss_certificate():
    """a = p, b = 1 − p is memoryless: one mode, and the LMI is the slack form of the lossy block program's, so both
    are solvable and both gains pass the independent second-moment test (ρ(T_p) < 1)."""
    p = 0.1
    chain = {"model": "gilbert_elliott", "p_fail": p, "p_recover": 1 - p}
    problem = unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(link_loss=chain))
    assert not problem.bursty_loss
    program = MarkovProgram(problem)
    assert program.modes == 1
    point = program.iterate(program.solve())
    assert point is not None
    independent = Evaluation(problem, point.gains).mean_square(problem.link_loss).value
    assert independent < 1 and markov_radius(problem, point.gains) == pytest.approx(independent, rel=1e-9)
    block = BlockProgram(problem)
    assert block.solve().usable
    assert Evaluation(problem, block.iterate().gains).mean_square(problem.link_loss).value < 1


@pytest.mark.parametrize(
    ("nodes", "states", "why"),
    [(MARKOV_MAX_MODE_EDGES + 1, 2, "bursty edges"), (3, 6, f"{MARKOV_MAX_ENTRIES}")],
)
def test_above_the_size_cap_the_program_is_skipped_with_the_field_and_the_reason(nodes, states, why):
    problem = unstable_ring_problem(0, nodes, states, 1.18, DesignOptions(link_loss=BURSTY))
    rung = plan(problem).rungs[-1]
    assert rung.program is Program.MARKOV_PROGRAM
    assert rung.skipped is not None and "options.link_loss" in rung.skipped and why in rung.skipped


def test_a_skipped_program_is_a_history_row_saying_why_and_no_unproven_gains_are_returned():
    problem = unstable_ring_problem(0, MARKOV_MAX_MODE_EDGES + 1, 2, 1.18, DesignOptions(link_loss=BURSTY))
    result = design(problem)
    last = result.history[-1]
    assert last.program == Program.MARKOV_PROGRAM and last.solver_status == "skipped"
    assert "options.link_loss" in last.note
    # nothing else was mean-square stable by the exact test, so nothing is returned
    assert result.outcome == "not_found" and result.gains is None
    assert "exact second-moment test" in result.message


def test_the_planned_sizes_are_cvxpys_compiled_program_with_bursty_and_memoryless_edges():
    mixed = {"1->2": BURSTY, "2->3": 0.1}  # one mode axis, one averaged edge with its own block row
    problem = unstable_ring_problem(0, 3, 2, 1.18, DesignOptions(link_loss=mixed))
    data, _, _ = MarkovProgram(problem)._program.get_problem_data("CLARABEL")
    sizes = footprint.sdp_sizes(footprint.Dimensions.of(problem), footprint.MARKOV)
    assert sizes.variables == data["c"].shape[0]
    assert sizes.cone_sides == tuple(data["dims"].psd) == (14, 14, 12, 2, 2, 2)
    assert sizes.equalities == data["dims"].zero
