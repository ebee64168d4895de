"""The design ladder as a table: which programs design() tries, in which order, decided without solving."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cvxpy
import numpy as np
import pytest

from dse_engine import DesignLimits, DesignOptions, Plan, Problem, ProblemError, Rung, design, paper_problem, plan
from dse_engine.synthesis.ladder import FACTOR_WIDTH_FROM, Program, Stage, run_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import ring_problem

NOISE = {"process": 0.01, "measurement": 0.1}
START = ["rate_retry", "continuation", "margin_retry", "scs_retry"]  # the robust start after the plain SDP
PLAIN = ["block_diagonal", *START]
MIN_VARIANCE = [*PLAIN, "min_variance", "min_variance_rescaled"]  # then the descent (SCS instead with lost messages)
BISECTION = ["bisection", "bisection_retry"]
CONDITIONAL = {"continuation", "margin_retry", "scs_retry", "bisection_retry", "min_variance_rescaled", "ccl"}

PROBLEMS = {
    "gb": lambda: paper_problem("gb"),  # N·n_x = 25
    "ring400": lambda: ring_problem(40, 10),
    "ring1000": lambda: ring_problem(100, 10),
}

# (problem, objective, lyapunov) → the programs of the plan, in order.
TABLE = {
    ("gb", "feasible", "auto"): [*PLAIN, "lmi_start", "ccl"],
    ("gb", "fastest", "auto"): ["block_diagonal", "rate_descent", *START, *BISECTION, "polish"],  # default: a candidate
    ("gb", "min_variance", "auto"): [*MIN_VARIANCE, "min_variance_descent"],
    ("ring400", "feasible", "auto"): ["factor_width", *PLAIN],
    ("ring400", "fastest", "auto"): ["rate_descent", *START, *BISECTION],  # no polish above N·n_x = 100
    # above N·n_x = 100: the fixed point first, the SDPs only if its gains do not verify
    ("ring400", "min_variance", "auto"): ["blue_start", "open_loop", *MIN_VARIANCE, "min_variance_descent"],
    ("ring1000", "feasible", "auto"): ["factor_width"],
    ("ring1000", "fastest", "auto"): ["factor_width"],
    ("ring1000", "min_variance", "auto"): [
        "blue_start",
        "open_loop",
        "factor_width_min_variance",
        "factor_width",
    ],  # no descent above N·n_x = 870
    ("gb", "feasible", "block_diagonal"): PLAIN,
    ("gb", "feasible", "full"): [*PLAIN, "lmi_start", "ccl"],
    ("gb", "feasible", "factor_width"): ["factor_width"],
    ("gb", "fastest", "block_diagonal"): ["block_diagonal", "rate_descent", *START, *BISECTION, "polish"],
    ("gb", "min_variance", "factor_width"): ["factor_width_min_variance", "factor_width"],
    ("ring400", "feasible", "block_diagonal"): PLAIN,
    ("ring400", "feasible", "factor_width"): ["factor_width"],
    ("ring400", "fastest", "factor_width"): ["factor_width"],
    ("ring1000", "min_variance", "factor_width"): ["factor_width_min_variance", "factor_width"],
}


@pytest.fixture(scope="module")
def problems():
    return {name: build() for name, build in PROBLEMS.items()}


def options(objective: str, lyapunov: str = "auto", **more) -> DesignOptions:
    noise = NOISE if objective == "min_variance" else None
    return DesignOptions(objective=objective, lyapunov=lyapunov, noise=noise, **more)


@pytest.mark.parametrize(("case", "objective", "lyapunov"), list(TABLE))
def test_the_plan_lists_the_programs_in_the_order_design_tries_them(problems, case, objective, lyapunov):
    ladder = plan(problems[case], options(objective, lyapunov))
    assert [rung.program.value for rung in ladder.rungs] == TABLE[case, objective, lyapunov]
    assert all(isinstance(rung, Rung) and rung.reason for rung in ladder.rungs)
    # A rung that runs only when the ones before it gave no answer says so.
    conditional = [rung for rung in ladder.rungs if rung.program.value in CONDITIONAL]
    assert all(rung.reason.startswith(("if ", "while ")) for rung in conditional)
    if Program.RATE_DESCENT in ladder.programs:  # the robust start and the bisection are its fallback
        fallback = [rung for rung in ladder.rungs if rung.program.value in {*START, *BISECTION}]
        assert all(rung.reason.startswith("if ") for rung in fallback)
        first = {rung.program.value: rung.reason for rung in fallback}
        assert all(first[p].startswith("if the rate descent certified nothing") for p in ("rate_retry", "bisection"))


def test_the_certificates_of_the_rungs(problems):
    by_program = {rung.program: rung.certificate for rung in plan(problems["gb"]).rungs}
    assert by_program[Program.BLOCK_DIAGONAL] == "block_diagonal" and by_program[Program.CCL] == "full"
    assert plan(problems["gb"], options("fastest")).rungs[-1].certificate == "full"  # the polish
    assert {rung.certificate for rung in plan(problems["ring1000"]).rungs} == {"factor_width"}
    ring400 = plan(problems["ring400"])
    assert [rung.certificate for rung in ring400.rungs][:2] == ["factor_width", "block_diagonal"]
    assert ring400.stages == (Stage.FACTOR_WIDTH, Stage.FEASIBLE) and not ring400.factor_width_final
    assert ring400.rungs[1].reason.startswith("if the factor-width certificate gave no verified gains")


def test_the_other_routes_of_the_ladder(problems):
    gb = problems["gb"]
    assert plan(gb, options("feasible", start="lmi")).programs == (Program.LMI_START, Program.CCL)
    # A required rate is a block-diagonal design; below 1 the plain SDP (λ = 1) is skipped.
    # If the robust start certifies no point at the rate, fastest's rate descent toward it, whatever the objective.
    assert [r.program.value for r in plan(gb, options("feasible", rate=0.9)).rungs] == [*START, "rate_descent"]
    assert [r.program.value for r in plan(gb, options("feasible", rate=1.0)).rungs] == PLAIN
    variance = [r.program.value for r in plan(gb, options("min_variance", rate=0.9)).rungs]
    assert variance[:5] == [*START, "rate_descent"] and variance[5] == "min_variance"
    assert "rate_descent" not in plan(gb, options("feasible", rate=0.9, link_loss=0.005)).programs
    # Where the full Q is not affordable, feasible is the block-diagonal design.
    small = DesignLimits(max_full_stacked_states=10)
    assert plan(gb, limits=small).stages == (Stage.FEASIBLE,)
    # The factor-width threshold is N·n_x ≥ 100, for feasible only.
    at, below = ring_problem(10, 10), ring_problem(9, 11)
    assert at.stacked_states == FACTOR_WIDTH_FROM and below.stacked_states == 99
    assert plan(at).rungs[0].program is Program.FACTOR_WIDTH
    assert plan(below).stages == (Stage.FEASIBLE,)
    assert plan(at, options("fastest")).rungs[-1].program is Program.POLISH  # polish up to N·n_x = 100


def test_the_plan_refuses_what_design_refuses(problems):
    for case, lyapunov in (("ring400", "full"), ("ring1000", "block_diagonal")):
        with pytest.raises(ProblemError) as refused:
            plan(problems[case], options("feasible", lyapunov))
        assert refused.value.errors[0].field == "options.lyapunov"
    with pytest.raises(ProblemError):
        plan(problems["gb"], options("fastest", "full"))
    # The service's limits for a stored explicit choice run it whatever its size.
    accepted = DesignLimits(max_full_stacked_states=10**9, max_block_diagonal_stacked_states=10**9)
    explicit = run_limits(options("feasible", "block_diagonal"), DesignLimits(), accepted)
    assert plan(problems["ring1000"], options("feasible", "block_diagonal"), explicit).programs[0] == "block_diagonal"
    assert run_limits(options("feasible"), DesignLimits(), accepted) == DesignLimits()


def test_plan_solves_nothing(problems, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("plan() solved an SDP")

    monkeypatch.setattr(cvxpy.Problem, "solve", refuse)
    monkeypatch.setattr(cvxpy.Problem, "__init__", refuse)
    for case in PROBLEMS:
        for objective in ("feasible", "fastest", "min_variance"):
            ladder = plan(problems[case], options(objective))
            assert isinstance(ladder, Plan) and ladder.rungs


def test_plan_imports_no_solver():
    code = (
        "import sys; from dse_engine import paper_problem, plan; print(plan(paper_problem('gb')));"
        " assert 'cvxpy' not in sys.modules, 'cvxpy imported'"
    )
    finished = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert finished.returncode == 0, finished.stderr
    assert "1. block_diagonal" in finished.stdout and "[full]" in finished.stdout


def test_the_plan_as_a_document(problems):
    document = plan(problems["ring1000"], options("min_variance")).to_dict()
    assert document["stacked_states"] == 1000 and document["lyapunov"] == "auto"
    assert [rung["program"] for rung in document["rungs"][:2]] == ["blue_start", "open_loop"]
    assert document["rungs"][2] == {
        "program": "factor_width_min_variance",
        "certificate": "factor_width",
        "reason": document["rungs"][2]["reason"],
        "stage": "factor_width",
        "memory_mb": document["rungs"][2]["memory_mb"],
        "seconds": document["rungs"][2]["seconds"],
        "skipped": None,
    }
    assert "N·n_x = 1000 > 400" in document["rungs"][2]["reason"]
    assert document["rungs"][2]["memory_mb"] > 0 and document["rungs"][2]["seconds"] > 0


def scalar_ring(n_nodes: int, options: DesignOptions | None = None) -> Problem:
    edges = [(str(i + 1), str((i + 1) % n_nodes + 1)) for i in range(n_nodes)]
    return Problem.build(1.2 * np.eye(1), [np.eye(1)] * n_nodes, edges, options=options)


def follows(history: list[str], ladder: Plan) -> bool:
    """Whether the history's programs are a subsequence of the plan's, in order: each row is the rung's it is at
    (a rung may record several rows, and the programs it declares in ``records``) or a later rung's."""
    at = 0
    for program in history:
        if ladder.rungs[at].writes(program):
            continue
        later = [k for k in range(at + 1, len(ladder.rungs)) if ladder.rungs[k].program == program]
        if not later:
            return False
        at = later[0]
    return True


def test_follows_is_order_sensitive(problems):
    ladder = plan(problems["gb"], options("fastest"))
    assert follows(["block_diagonal", "rate_descent", "rate_descent", "polish", "polish"], ladder)
    assert follows(["rate_retry", "continuation", "continuation", "bisection", "bisection_retry", "bisection"], ladder)
    assert not follows(["rate_descent", "block_diagonal"], ladder)
    assert not follows(["polish", "bisection"], ladder)


def test_the_history_of_a_design_follows_its_plan_in_order(paper_designs):
    problem, result = paper_designs("gb")
    assert result.history[0].program == plan(problem).rungs[0].program
    assert follows([row.program for row in result.history], plan(problem))
    for small in (
        scalar_ring(6, DesignOptions(objective="fastest")),
        scalar_ring(6, DesignOptions(objective="min_variance", noise=NOISE)),
        scalar_ring(6, DesignOptions(lyapunov="factor_width")),
        scalar_ring(100),
    ):
        ran = [row.program for row in design(small).history]
        ladder = plan(small)
        assert ran[0] == ladder.rungs[0].program
        assert follows(ran, ladder), (ran, ladder.programs)


def test_every_rung_has_an_action_or_is_recorded_by_an_earlier_one(problems):
    from dse_engine.synthesis.design import action

    for case in PROBLEMS:
        for objective in ("feasible", "fastest", "min_variance"):
            ladder = plan(problems[case], options(objective))
            for k, rung in enumerate(ladder.rungs):
                if rung.action is None:
                    assert any(rung.program in earlier.records for earlier in ladder.rungs[:k])
                else:
                    assert callable(action(rung))


def test_a_row_of_another_program_than_the_running_rungs_is_refused(problems):
    from dse_engine.synthesis.run import DesignRun, PlanDrift, Step
    from dse_engine.synthesis.solver import SolveReport

    ladder = plan(problems["gb"], options("fastest"))
    run = DesignRun(problems["gb"], None, None)
    run.rung = ladder.rungs[ladder.programs.index(Program.BISECTION)]
    report = SolveReport("solver_error", None, 0.0)
    run.record(Step(Program.BISECTION_RETRY, report, 0.5))  # the bisection records its retries
    with pytest.raises(PlanDrift):
        run.record(Step(Program.CONTINUATION, report, 0.5))
    assert [row.program for row in run.history] == ["bisection_retry"]


@pytest.mark.parametrize(
    ("more", "field", "why"),
    [
        ({"start": "lmi", "lyapunov": "block_diagonal"}, "options.start", "options.lyapunov 'block_diagonal'"),
        ({"start": "lmi", "lyapunov": "factor_width"}, "options.start", "options.lyapunov 'factor_width'"),
        ({"start": "lmi", "objective": "fastest"}, "options.start", "objective 'fastest'"),
        ({"start": "lmi", "rate": 0.5}, "options.start", "options.rate"),
        ({"tolerance": 1e-3, "lyapunov": "block_diagonal"}, "options.tolerance", "options.lyapunov"),
        ({"max_iterations": 5, "objective": "fastest"}, "options.max_iterations", "objective 'fastest'"),
    ],
)
def test_an_option_of_algorithm_1_is_refused_where_the_design_does_not_run_it(problems, more, field, why):
    """Refused, not silently ignored: the result would say start block_diagonal, or the CCL settings never apply."""
    with pytest.raises(ProblemError) as refused:
        plan(problems["gb"], DesignOptions(**more))
    (error,) = refused.value.errors
    assert error.field == field and "does not run Algorithm 1" in error.message and why in error.message


def test_an_option_of_algorithm_1_is_taken_where_it_runs_or_left_at_its_default(problems):
    gb = problems["gb"]
    for more in ({"start": "lmi"}, {"tolerance": 1e-3, "max_iterations": 5}, {"lyapunov": "full", "start": "lmi"}):
        assert Stage.ALGORITHM_1 in plan(gb, DesignOptions(**more)).stages
    # the defaults, written out as a stored document has them, are no choice of the user's
    assert plan(gb, DesignOptions(objective="fastest", start="block_diagonal", tolerance=1e-6, max_iterations=100))
    # above N·n_x = 40, auto does not run Algorithm 1
    with pytest.raises(ProblemError) as refused:
        plan(gb, DesignOptions(start="lmi"), DesignLimits(max_full_stacked_states=10))
    assert "N·n_x = 25 is above 10" in refused.value.errors[0].message


def test_with_late_messages_the_plan_says_what_runs_after_its_rungs():
    problem = paper_problem("gb")
    delayed = plan(problem, problem.options.model_copy(update={"link_delay": 3, "objective": "fastest"}))
    assert delayed.programs == plan(problem, problem.options.model_copy(update={"objective": "fastest"})).programs
    assert "delayed error system" in delayed.then and "lower ρ(Z)" in delayed.then
    assert delayed.to_text().endswith(f"then: {delayed.then}") and delayed.to_dict()["then"] == delayed.then
    assert plan(problem).then is None
