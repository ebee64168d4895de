"""The planned footprint of each program: its compiled sizes against cvxpy's, and the budget the plan keeps."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dse_engine import DesignLimits, DesignOptions, Problem, ProblemError, design, paper_problem, plan
from dse_engine.model.options import NoiseSpec
from dse_engine.synthesis import footprint
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.ccl import CCLProgram
from dse_engine.synthesis.ladder import Program

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from big_plants import relative_ring
from problems import lossy_ring_problem, ring_problem

NOISE = NoiseSpec(process=1.0, measurement=1.0)


def noisy(problem, **update):
    return problem.with_options(problem.options.model_copy(update={"noise": NOISE, **update}))


PROBLEMS = {
    "gb": lambda: noisy(paper_problem("gb")),
    "ga": lambda: noisy(paper_problem("ga")),
    "relative_ring_3": lambda: noisy(relative_ring(3)),
    "ring_5x3": lambda: noisy(ring_problem(5, 3)),
    "lossy_ring_4": lambda: noisy(lossy_ring_problem(4), link_loss=0.1),
}
BUILDERS = {
    "feasible": lambda p: BlockProgram(p)._program,
    "margin": lambda p: BlockProgram(p, "margin")._program,
    "min_variance": lambda p: BlockProgram(p, "min_variance")._program,
    "factor_width": lambda p: BlockProgram(p, cone="factor_width")._program,
    "factor_width_min_variance": lambda p: BlockProgram(p, "min_variance", cone="factor_width")._program,
    "full_q": lambda p: CCLProgram(p)._start,
}


@pytest.mark.parametrize("case", PROBLEMS)
@pytest.mark.parametrize("sdp", BUILDERS)
def test_the_size_formulas_are_cvxpys_compiled_problem(case, sdp):
    problem = PROBLEMS[case]()
    if problem.loses_messages and sdp in ("margin", "factor_width", "factor_width_min_variance"):
        pytest.skip("lossless only")
    data, _, _ = BUILDERS[sdp](problem).get_problem_data("CLARABEL")
    sizes = footprint.sdp_sizes(footprint.Dimensions.of(problem), sdp)
    assert sizes.variables == data["c"].shape[0]
    assert sizes.cone_sides == tuple(data["dims"].psd)
    assert sizes.equalities == data["dims"].zero and data["dims"].nonneg == 0
    assert sizes.rows == data["A"].shape[0]


def test_every_program_has_an_sdp_or_a_dense_model():
    for program in Program:
        assert program.value in footprint.SDP_OF or program.value in footprint.DENSE
        assert program.value in footprint.MODEL_OF
    assert footprint.BLUE_START in footprint.MODEL_OF and footprint.VERIFICATION in footprint.MODEL_OF


def test_the_estimates_grow_with_the_network():
    small, large = footprint.Dimensions.of(relative_ring(4)), footprint.Dimensions.of(relative_ring(6))  # θ ≤ 4000
    for key in [*footprint.SDP_OF, *footprint.DENSE]:
        assert footprint.estimate(large, key).memory_mb > footprint.estimate(small, key).memory_mb > 0
        assert footprint.estimate(large, key).seconds > footprint.estimate(small, key).seconds > 0


def test_the_descent_keeps_a_dense_metric_up_to_4000_gains_then_an_lbfgs_memory():
    dims = footprint.Dimensions.of(relative_ring(7))  # θ = 3164
    larger = footprint.Dimensions.of(relative_ring(9))  # θ = 6516
    assert dims.gains <= footprint.DENSE_METRIC_UP_TO < larger.gains
    m = dims.stacked
    assert footprint.sizes(dims, "min_variance_descent").metric > dims.gains**2 > 10 * m * m
    lbfgs = footprint.sizes(larger, "min_variance_descent").metric
    assert lbfgs == 10 * larger.stacked**2 + footprint.LBFGS_VECTORS * larger.gains


def test_a_plan_at_a_small_budget_skips_the_big_rungs_and_says_why():
    problem = ring_problem(40, 10)  # N·n_x = 400: the factor-width certificate first, then the block-diagonal SDP
    whole = plan(problem)
    factor_width, block = whole.rungs[0], whole.rungs[whole.programs.index(Program.BLOCK_DIAGONAL)]
    assert factor_width.program is Program.FACTOR_WIDTH and not any(rung.skipped for rung in whole.rungs)
    assert factor_width.footprint.memory_mb < block.footprint.memory_mb
    budget = DesignLimits(memory_budget_mb=int((factor_width.footprint.memory_mb + block.footprint.memory_mb) / 2))
    ladder = plan(problem, limits=budget)
    assert ladder.programs == whole.programs  # a skipped rung stays in the plan
    assert ladder.rungs[0].skipped is None
    skipped = ladder.rungs[ladder.programs.index(Program.BLOCK_DIAGONAL)].skipped
    assert skipped == (
        f"estimated {footprint.format_memory(block.footprint.memory_mb)} > the design's memory budget of"
        f" {footprint.format_memory(budget.memory_budget_mb)}"
    )
    assert all(rung.skipped for rung in ladder.rungs[1:])  # the robust start: one program, one estimate
    assert f"SKIPPED: {skipped}" in ladder.to_text()
    assert ladder.to_dict()["rungs"][1]["skipped"] == skipped


def test_nothing_fits_the_budget_is_refused():
    problem = relative_ring(5)
    with pytest.raises(ProblemError) as refused:
        plan(problem, limits=DesignLimits(memory_budget_mb=1))
    (error,) = refused.value.errors
    assert error.field == "options"
    assert "fits the design's memory budget" in error.message and "1 MB" in error.message


def test_the_plan_carries_the_estimates():
    ladder = plan(paper_problem("gb"))
    document = ladder.to_dict()
    for row, rung in zip(document["rungs"], ladder.rungs, strict=True):
        assert row["memory_mb"] == round(rung.footprint.memory_mb) and row["seconds"] >= 0
        assert row["skipped"] is None
    assert "~" in ladder.to_text().splitlines()[1]


def test_a_skipped_rung_is_not_run_and_its_row_says_why(monkeypatch):
    from dse_engine.synthesis import ladder

    def descent_too_large(problem, program, settings=None):
        found = footprint.estimate(problem, program, settings)
        return replace(found, memory_mb=10**6) if program is Program.MIN_VARIANCE_DESCENT else found

    monkeypatch.setattr(ladder, "estimate", descent_too_large)
    edges = [(str(i + 1), str((i + 1) % 6 + 1)) for i in range(6)]
    problem = Problem.build(1.2 * np.eye(1), [np.eye(1)] * 6, edges, options=DesignOptions(objective="min_variance"))
    problem = noisy(problem)
    result = design(problem, limits=DesignLimits(memory_budget_mb=10**5))
    rows = [row for row in result.history if row.program == "min_variance_descent"]
    assert [row.solver_status for row in rows] == ["skipped"]
    assert rows[0].note == "not run: estimated 976.6 GB > the design's memory budget of 97.7 GB"
    assert result.outcome == "feasible"
