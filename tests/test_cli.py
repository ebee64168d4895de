"""The ``dse`` command line (:mod:`dse_cli`), run in-process on temporary files."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dse_cli.main import main
from dse_cli.output import EXIT_INVALID, EXIT_OK, ending
from dse_engine import (
    Gains,
    NoiseSpec,
    StochasticLimits,
    paper_document,
    paper_problem,
    parse_problem,
    simulate,
    verify,
)
from dse_engine.checks.delays import delay_figures
from dse_engine.checks.random_delays import random_delay_figures
from dse_engine.examples import PAPER_CASES

ANALYSIS_KEYS = {
    "jointly_detectable",
    "marginally_jointly_detectable",
    "strongly_connected",
    "minimal_strong_digraph",
    "nodes",
    "source_components",
}

# x(t+1) = 1.2 x(t), measured by both nodes, which talk both ways.
SCALAR_PROBLEM = {
    "system": {"A": [[1.2]]},
    "nodes": [{"id": "1", "C": [[1.0]]}, {"id": "2", "C": [[1.0]]}],
    "edges": [{"source": "1", "target": "2"}, {"source": "2", "target": "1"}],
}


def write_json(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(data), encoding="utf-8")
    return path


def scalar_result() -> dict[str, Any]:
    # L_i = −1.2 + k_i with W = I and M = 0 gives S = diag(k_1, k_2) = diag(0.5, −0.25).
    problem = parse_problem(SCALAR_PROBLEM)
    gains = Gains(
        W=np.eye(2),
        L=(np.array([[-0.7]]), np.array([[-1.45]])),
        M=(np.zeros((1, 1)), np.zeros((1, 1))),
    )
    return {"outcome": "feasible", "gains": gains.to_document(problem).model_dump()}


def test_analyze_prints_the_analysis_of_a_shipped_example(capsys):
    with resources.as_file(resources.files("dse_engine.examples") / PAPER_CASES["gb"]) as path:
        assert main(["analyze", str(path)]) == EXIT_OK
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= ANALYSIS_KEYS
    assert data["jointly_detectable"] and data["marginally_jointly_detectable"]
    assert data["strongly_connected"] and not data["minimal_strong_digraph"]
    assert data["redundant_edges"] == [{"source": "2", "target": "4"}]
    assert list(data["nodes"]) == ["1", "2", "3", "4", "5"]


def test_analyze_writes_to_the_output_file(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    output = tmp_path / "analysis.json"
    assert main(["analyze", str(problem), "-o", str(output)]) == EXIT_OK
    assert capsys.readouterr().out == ""
    assert set(json.loads(output.read_text(encoding="utf-8"))) >= ANALYSIS_KEYS


def test_invalid_problem_exits_2_naming_every_field(tmp_path, capsys):
    document = json.loads(json.dumps(SCALAR_PROBLEM))
    document["system"]["A"] = [[1.0, 2.0]]
    document["edges"].append({"source": "1", "target": "9"})
    problem = write_json(tmp_path / "problem.json", document)
    assert main(["analyze", str(problem)]) == EXIT_INVALID
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [
        "error: system.A must be square, got 1×2",
        "error: edges[2].target '9' is not a node",
    ]


def test_wrong_type_in_the_problem_file_names_its_path(tmp_path, capsys):
    document = json.loads(json.dumps(SCALAR_PROBLEM))
    document["nodes"][1]["C"] = [[True, "x"]]
    problem = write_json(tmp_path / "problem.json", document)
    assert main(["analyze", str(problem)]) == EXIT_INVALID
    assert "error: nodes[1].C[0][1]" in capsys.readouterr().err


@pytest.mark.parametrize("contents", [None, "{not json"], ids=["missing", "not JSON"])
def test_unreadable_problem_file_exits_2(tmp_path, capsys, contents):
    path = tmp_path / "problem.json"
    if contents is not None:
        path.write_text(contents, encoding="utf-8")
    assert main(["analyze", str(path)]) == EXIT_INVALID
    assert str(path) in capsys.readouterr().err


def test_example_write_dir_writes_the_three_packaged_problems(tmp_path, capsys):
    target = tmp_path / "examples"
    assert main(["example", "paper", "--write-dir", str(target)]) == EXIT_OK
    assert sorted(p.name for p in target.iterdir()) == sorted(PAPER_CASES.values())
    packaged = resources.files("dse_engine.examples")
    for case, name in PAPER_CASES.items():
        written = json.loads((target / name).read_text(encoding="utf-8"))
        assert written == json.loads(packaged.joinpath(name).read_text(encoding="utf-8"))
        problem = parse_problem(written)
        assert np.array_equal(problem.A, paper_problem(case).A)
    assert capsys.readouterr().out.split() == [str(target / name) for name in PAPER_CASES.values()]


def test_example_write_dir_for_one_case(tmp_path):
    assert main(["example", "paper", "--case", "ga", "--write-dir", str(tmp_path)]) == EXIT_OK
    assert [p.name for p in tmp_path.iterdir()] == [PAPER_CASES["ga"]]


def test_simulate_a_result_file(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result = write_json(tmp_path / "result.json", scalar_result())
    arguments = ["simulate", str(problem), str(result), "--steps", "20", "--x0", "[2.0]"]
    assert main([*arguments, "--xhat0", "[[1.0], [0.0]]"]) == EXIT_OK
    norms = json.loads(capsys.readouterr().out)["error_norms"]
    # e_1(t) = 0.5^t · (2 − 1), e_2(t) = (−0.25)^t · (2 − 0).
    assert_allclose(norms["1"], 0.5 ** np.arange(21), rtol=1e-12)
    assert_allclose(norms["2"], 2 * 0.25 ** np.arange(21), rtol=1e-12)


def test_simulate_with_seed_and_trajectories_matches_the_library(tmp_path, capsys):
    problem_path = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result_path = write_json(tmp_path / "result.json", scalar_result())
    output = tmp_path / "simulation.json"
    arguments = ["simulate", str(problem_path), str(result_path), "--steps", "8", "--seed", "3"]
    assert main([*arguments, "--trajectories", "-o", str(output)]) == EXIT_OK
    assert capsys.readouterr().out == ""
    data = json.loads(output.read_text(encoding="utf-8"))
    problem = parse_problem(SCALAR_PROBLEM)
    gains = Gains.from_document(scalar_result()["gains"], problem)
    expected = simulate(problem, gains, 8, seed=3, trajectories=True)
    assert_allclose(data["trajectories"]["x"], expected.x, rtol=0)
    assert_allclose(data["error_norms"]["2"], expected.error_norms[:, 1], rtol=0)
    assert data["precision_note"] is None


def test_simulate_takes_as_many_steps_as_the_service_by_default(tmp_path, capsys):
    from service.config import Settings

    limit = Settings.model_fields["max_simulation_steps"].default  # DSE_MAX_SIMULATION_STEPS unset
    assert StochasticLimits().max_steps == limit  # dse compare's and dse simulate --runs' limit
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result = write_json(tmp_path / "result.json", scalar_result())
    assert main(["simulate", str(problem), str(result), "--steps", str(limit + 1)]) == EXIT_INVALID
    assert f"steps must be between 0 and {limit}" in capsys.readouterr().err
    assert main(["simulate", str(problem), str(result), "--steps", str(limit), "-o", str(tmp_path / "s.json")]) == 0


def test_the_progress_line_names_the_row_index_as_the_api_does(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    assert main(["design", str(problem), "-o", str(tmp_path / "result.json")]) == EXIT_OK
    rows = json.loads((tmp_path / "result.json").read_text(encoding="utf-8"))["history"]
    lines = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("feasible")]
    assert [line.split()[:2] for line in lines] == [["index", str(row["index"])] for row in rows]
    # The NMI column judges the row's own Q, in words and by its sign.
    for line, row in zip(lines, rows, strict=True):
        verdict = "holds" if row["nmi_max_eigenvalue"] < 0 and row["spectral_radius"] < 1 else "not met"
        assert f"NMI of Q: {verdict}" in line and f"λmax(SᵀQS−Q) = {row['nmi_max_eigenvalue']:+.3e}" in line


def test_simulate_a_result_without_gains_exits_2(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result = write_json(tmp_path / "result.json", {"outcome": "not_found", "message": "no gains"})
    assert main(["simulate", str(problem), str(result)]) == EXIT_INVALID
    assert "has no gains (outcome: not_found)" in capsys.readouterr().err


def test_simulate_gains_that_do_not_fit_exit_2(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result = scalar_result()
    del result["gains"]["L"]["2"]
    result_path = write_json(tmp_path / "result.json", result)
    assert main(["simulate", str(problem), str(result_path)]) == EXIT_INVALID
    assert "error: gains.L has no gain for node '2'" in capsys.readouterr().err


def test_simulate_with_a_wrong_x0_exits_2(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result = write_json(tmp_path / "result.json", scalar_result())
    assert main(["simulate", str(problem), str(result), "--x0", "[1.0, 2.0]"]) == EXIT_INVALID
    assert "error: x0" in capsys.readouterr().err


def test_simulate_with_a_ragged_x0_exits_2(tmp_path):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result = write_json(tmp_path / "result.json", scalar_result())
    assert main(["simulate", str(problem), str(result), "--x0", "[[1.0], []]"]) == EXIT_INVALID


def test_design_then_simulate_a_scalar_problem(tmp_path, capsys):
    problem_path = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    result_path = tmp_path / "result.json"
    assert main(["design", str(problem_path), "--quiet", "-o", str(result_path)]) == EXIT_OK
    assert capsys.readouterr().err.startswith("feasible:")
    document = json.loads(result_path.read_text(encoding="utf-8"))
    assert document["outcome"] == "feasible"
    problem = parse_problem(SCALAR_PROBLEM)
    verification = verify(problem, Gains.from_document(document["gains"], problem))
    assert verification.passed and verification.spectral_radius < 1

    assert main(["simulate", str(problem_path), str(result_path), "--steps", "30"]) == EXIT_OK
    norms = json.loads(capsys.readouterr().out)["error_norms"]
    expected = simulate(problem, Gains.from_document(document["gains"], problem), 30, seed=0)
    assert_allclose(norms["1"], expected.error_norms[:, 0], rtol=0)


@pytest.mark.parametrize(
    ("status", "outcome", "expected"),
    [
        ("succeeded", "not_detectable", "add a sensor"),
        ("succeeded", "solver_failed", "dse tried"),
        ("failed", None, "submit again"),
        ("cancelled", None, "submit again"),
    ],
)
def test_every_ending_without_gains_has_a_hint(status, outcome, expected):
    code, lines = ending(status, outcome, "how it ended", "what raised")
    first, hint = lines.splitlines()
    assert code == 1 and hint.startswith("hint:") and expected in hint
    assert first.startswith(f"{outcome or status}:")


@pytest.mark.parametrize(
    ("outcome", "options", "programs", "expected", "never"),
    [
        # lost messages: the lossy programs are block-diagonal only, and lyapunov 'full' is refused with them
        ("lmi_infeasible", {"link_loss": 0.005}, ["block_diagonal"], "lower options.link_loss", ["'auto'", "'full'"]),
        # a user who has auto (Algorithm 1 already ran) is not told to try auto
        ("lmi_infeasible", {}, ["block_diagonal", "lmi_start"], "strengthen the problem", ["'auto'", "'full'"]),
        ("lmi_infeasible", {"lyapunov": "block_diagonal"}, ["block_diagonal"], "'auto' or 'full'", []),
        ("lmi_infeasible", {"objective": "fastest"}, ["rate_descent"], "objective 'feasible'", ["lyapunov"]),
        ("not_found", {"rate": 0.05}, ["rate_retry"], "raise options.rate", ["options.start", "strengthen"]),
        ("not_found", {"start": "lmi"}, ["lmi_start", "ccl"], "try options.start 'block_diagonal'", []),
        ("solver_failed", {"objective": "fastest"}, ["rate_descent"], "scale A and C", ["options.start"]),
    ],
)
def test_the_hint_of_an_ending_is_one_the_options_can_follow(outcome, options, programs, expected, never):
    code, lines = ending("succeeded", outcome, "how it ended", None, options, programs)
    hint = lines.splitlines()[1]
    assert code == 1 and expected in hint
    assert not [words for words in never if words in hint], hint


def test_design_refuses_a_link_loss_above_the_floor_at_once(tmp_path, capsys):
    document = paper_document("gb")
    document.setdefault("options", {})["link_loss"] = 0.05
    assert main(["design", str(write_json(tmp_path / "lossy.json", document)), "-q"]) == EXIT_INVALID
    error = capsys.readouterr().err
    assert "options.link_loss" in error and "loss floor of this plant and graph is 0.01" in error
    assert "hint" not in error


def test_simulate_with_noise_and_lost_messages_adds_the_monte_carlo_statistics(gb_files, tmp_path):
    output = tmp_path / "noisy.json"
    noise = json.dumps({"process": 0.01, "measurement": 0.1})
    arguments = ["simulate", *map(str, gb_files), "--steps", "40", "--runs", "8", "--seed", "5"]
    assert main([*arguments, "--noise", noise, "--link-loss", "0.01", "-o", str(output)]) == EXIT_OK
    data = json.loads(output.read_text(encoding="utf-8"))
    assert set(data["rmse"]) == {"1", "2", "3", "4", "5"} and len(data["rmse"]["1"]) == 41
    assert data["realised_loss_rate"] is not None and 0 <= data["realised_loss_rate"] < 0.1
    again = tmp_path / "again.json"
    assert main([*arguments, "--noise", noise, "--link-loss", "0.01", "-o", str(again)]) == EXIT_OK
    assert json.loads(again.read_text(encoding="utf-8")) == data  # the same seed gives the same numbers


def test_compare_names_the_centralised_floor_and_draws_the_comparison(gb_files, tmp_path, capsys):
    output, picture = tmp_path / "comparison.json", tmp_path / "comparison.png"
    noise = json.dumps({"process": 0.01, "measurement": 0.1})
    arguments = ["compare", *map(str, gb_files), "--steps", "200", "--runs", "10", "--noise", noise]
    assert main([*arguments, "-o", str(output), "--plot", str(picture)]) == EXIT_OK
    data = json.loads(output.read_text(encoding="utf-8"))
    assert set(data["estimators"]) == {"design", "centralized_kalman", "local_kalman", "kalman_consensus"}
    assert data["estimators"]["local_kalman"]["status"] == "not_applicable"  # no node of G_b sees everything alone
    floor = next(row for row in data["summary"] if row["estimator"] == "centralized_kalman")
    assert floor["ratio_to_centralized"] == 1.0
    assert picture.read_bytes().startswith(b"\x89PNG")
    summary = capsys.readouterr().out.splitlines()
    assert summary[0].split()[:5] == ["estimator", "status", "final", "RMSE", "mean"]
    assert [line.split()[0] for line in summary[1:5]] == [row["estimator"] for row in data["summary"]]
    assert summary[-1].startswith("information floor: mean MSE")
    assert main([*arguments, "--estimators", "design,oracle"]) == EXIT_INVALID
    assert "estimators[1]" in capsys.readouterr().err


def test_advise_names_the_sensor_that_makes_a_blind_network_work(tmp_path, capsys):
    blind = paper_document("gb")
    blind["nodes"][1]["C"] = [[0, 0, 0, 0, 0]]  # nobody measures x_2, the mode λ = 10
    problem = write_json(tmp_path / "blind.json", blind)
    changes = json.dumps(
        [
            {"kind": "add_sensor", "node": "3", "row": [0, 0, 1, 1, 0]},
            {"kind": "add_sensor", "node": "4", "row": [0, 1, 0, 0, 0]},
        ]
    )
    output = tmp_path / "study.json"
    assert main(["advise", str(problem), "--changes", changes, "--workers", "1", "-o", str(output)]) == EXIT_OK
    study = json.loads(output.read_text(encoding="utf-8"))
    assert study["base"]["outcome"] == "not_detectable"
    assert study["best"]["change"] == {"kind": "add_sensor", "node": "4", "row": [0.0, 1.0, 0.0, 0.0, 0.0]}
    gains = study["best"]["result"]["gains"]
    better = parse_problem(
        {
            **blind,
            "nodes": [*blind["nodes"][:3], {"id": "4", "C": [[0, 0, 0, 1, 0], [0, 1, 0, 0, 0]]}, blind["nodes"][4]],
        }
    )
    assert verify(better, Gains.from_document(gains, better)).passed  # the top result's design verifies
    err = capsys.readouterr().err
    assert "[2/2]" in err and "node 4" in study["summary"]


class StudyService:
    """A stand-in for the service behind `dse advise --server`: a study of two candidates, one finished per poll."""

    base_url = "http://dse.test"

    def __init__(self) -> None:
        self.body: dict[str, Any] | None = None
        edge = {"kind": "add_edge", "source": "1", "target": "3"}
        sensor = {"kind": "add_sensor", "node": "4", "row": [0.0, 1.0, 0.0, 0.0, 0.0]}
        first = {"change": edge, "outcome": "feasible", "spectral_radius": 0.6651, "mse": None, "design_id": 5}
        second = {"change": sensor, "outcome": "not_detectable", "spectral_radius": None, "mse": None, "design_id": 6}
        running = {"id": 1, "status": "running", "progress": {"done": 1, "total": 2}, "results": [first]}
        done = {**running, "status": "succeeded", "progress": {"done": 2, "total": 2}, "results": [first, second]}
        self.documents = iter([running, {**done, "summary": "Adding edge 1→3 ranks first."}])

    def __enter__(self) -> StudyService:
        return self

    def __exit__(self, *exception: object) -> None:
        pass

    def submit_study(self, body: dict[str, Any], idempotency_key: str | None = None) -> dict[str, Any]:
        self.body = body
        return {"id": 1, "status": "queued"}

    def study(self, study_id: int) -> dict[str, Any]:
        return next(self.documents)


def test_advise_on_a_service_prints_the_lines_a_local_study_prints(tmp_path, capsys, monkeypatch):
    import dse_cli.commands.advise

    service = StudyService()
    monkeypatch.setattr(dse_cli.commands.advise, "client", lambda args: service)
    problem = write_json(tmp_path / "ga.json", paper_document("ga"))
    argv = ["advise", str(problem), "--changes", "add-edge,add_sensor", "--server", service.base_url, "--wait"]
    argv += ["--noise", '{"process": 0.01, "measurement": 0.1}']
    assert main([*argv, "--poll", "0", "-o", str(tmp_path / "study.json")]) == EXIT_OK
    lines = capsys.readouterr().err.splitlines()
    assert "[1/2] adding edge 1→3: feasible, ρ(S) = 0.665" in lines
    assert "[2/2] adding a sensor of x_2 at node 4: not_detectable" in lines
    assert service.body is not None and service.body["changes"] == ["add-edge", "add_sensor"]  # the service takes both
    assert service.body["problem"]["options"]["noise"] == {"process": 0.01, "measurement": 0.1}


def test_design_with_objective_fastest_writes_its_certificate(tmp_path, capsys):
    problem = write_json(tmp_path / "gb.json", paper_document("gb"))
    output = tmp_path / "fast.json"
    assert main(["design", str(problem), "--objective", "fastest", "-o", str(output)]) == EXIT_OK
    result = json.loads(output.read_text(encoding="utf-8"))
    assert result["certificate"]["rate_bound"] < 0.4 and result["performance"]["spectral_radius"] < 0.4
    err = capsys.readouterr().err
    assert "The design's Q certifies the decay rate λ" in err
    # The rate search's solver failures and the polish's uncertified rounds are expected: each row says why.
    searching = ("rate_descent", "bisection", "bisection_retry")
    for row in result["history"]:
        expected = row["program"] == "polish" or (row["solver_status"] == "error" and row["program"] in searching)
        assert bool(row["note"]) == expected, row
        if expected:
            assert f"({row['note']})" in err
    assert any(row["program"] == "polish" for row in result["history"])


def test_design_plan_lists_the_programs_without_solving(tmp_path, capsys):
    problem = write_json(tmp_path / "gb.json", paper_document("gb"))
    assert main(["design", str(problem), "--plan", "--objective", "fastest"]) == EXIT_OK
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "N·n_x = 25, objective fastest, lyapunov auto:" and "1. block_diagonal" in lines[1]
    assert "2. rate_descent" in lines[2]
    output = tmp_path / "plan.json"
    assert main(["design", str(problem), "--plan", "--lyapunov", "factor_width", "-o", str(output)]) == EXIT_OK
    rungs = json.loads(output.read_text(encoding="utf-8"))["rungs"]
    assert [rung["program"] for rung in rungs] == ["factor_width"]


@pytest.mark.parametrize("lyapunov", ["auto", "full", "block_diagonal", "factor_width"])
def test_design_takes_every_lyapunov_mode_the_engine_has(tmp_path, lyapunov):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    output = tmp_path / "result.json"
    assert main(["design", str(problem), "--lyapunov", lyapunov, "-q", "-o", str(output)]) == EXIT_OK
    result = json.loads(output.read_text(encoding="utf-8"))
    assert result["outcome"] == "feasible" and result["verification"]["passed"]


def test_compare_prints_the_summary_and_writes_the_series_only_with_output(gb_files, tmp_path, capsys):
    """Without -o the terminal gets one line per estimator, not the per-step RMSE; -o FILE has the series."""
    arguments = ["compare", *map(str, gb_files), "--steps", "50", "--noise", "0.01,0.1"]
    assert main(arguments) == EXIT_OK
    printed = capsys.readouterr().out
    assert len(printed.splitlines()) == 6  # the header, four estimators, the information floor
    design_row = printed.splitlines()[1].split()
    assert design_row[:2] == ["design", "ok"] and float(design_row[2]) > 0  # its final RMSE
    output = tmp_path / "comparison.json"
    assert main([*arguments, "-o", str(output)]) == EXIT_OK
    assert capsys.readouterr().out == printed
    rmse = json.loads(output.read_text(encoding="utf-8"))["estimators"]["design"]["rmse"]
    assert all(len(series) == 51 for series in rmse.values())
    mean_final = np.mean([series[-1] for series in rmse.values()])
    assert float(design_row[2]) == pytest.approx(mean_final, rel=1e-3)


def test_design_flags_override_noise_loss_rate_and_objective(tmp_path, capsys):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    output = tmp_path / "result.json"
    flags = ["--noise", "0.01,0.1", "--objective", "min_variance", "--link-loss", "0.05", "--rate", "0.9"]
    assert main(["design", str(problem), *flags, "-q", "-o", str(output)]) == EXIT_OK
    result = json.loads(output.read_text(encoding="utf-8"))
    performance = result["performance"]
    assert result["outcome"] == "feasible" and performance["spectral_radius"] <= 0.9
    assert performance["steady_state_mse"]["1"] > 0 and performance["lossy_steady_state_mse"]["1"] > 0  # noise, loss
    assert any(row["program"].startswith("min_variance") for row in result["history"]), result["history"]


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--rate", "2"], "options.rate: "),
        (["--noise", "0.01,x"], "--noise '0.01,x' is neither numbers nor JSON"),
        (["--noise", "[1]"], "give two variances PROCESS,MEASUREMENT"),
        (["--noise", '{"process": [[1, 0]]}'], "options.noise.process"),
        (["--link-loss", '{"1->9": 0.1}'], "options.link_loss['1->9']: '1->9' is not an edge"),
        (["--tolerance", "5"], "options.tolerance: Input should be less than or equal to 1"),
    ],
)
def test_design_flags_that_make_the_options_invalid_exit_2_naming_the_option(tmp_path, capsys, flags, message):
    problem = write_json(tmp_path / "problem.json", SCALAR_PROBLEM)
    assert main(["design", str(problem), *flags, "--plan"]) == EXIT_INVALID
    assert message in capsys.readouterr().err


def test_noise_flag_takes_two_variances_or_the_document_json():
    from dse_cli.inputs import noise_value

    assert noise_value("0.01,0.1") == {"process": 0.01, "measurement": 0.1}
    assert noise_value('{"process": 0.01, "measurement": {"1": 0.1}}') == {"process": 0.01, "measurement": {"1": 0.1}}


def test_example_write_dir_imports_no_solver(tmp_path):
    code = (
        "import sys; from dse_cli.main import main;"
        f" main(['example', 'paper', '--write-dir', {str(tmp_path)!r}]);"
        " loaded = [name for name in ('cvxpy', 'scipy', 'matplotlib') if name in sys.modules];"
        " assert not loaded, loaded"
    )
    finished = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert finished.returncode == 0, finished.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted(PAPER_CASES.values())


def test_design_and_simulate_take_link_delay(tmp_path, capsys):
    """`dse design --link-delay 3` designs G_b for messages 3 steps late; `dse simulate --link-delay 3` of it
    reports the delayed system's exact MSE."""
    problem_path = write_json(tmp_path / "gb.json", paper_document("gb"))
    result_path = tmp_path / "late.json"
    assert main(["design", str(problem_path), "--link-delay", "3", "-q", "-o", str(result_path)]) == EXIT_OK
    result = json.loads(result_path.read_text())
    assert result["outcome"] == "feasible" and result["performance"]["delayed_states"] == 115
    simulation = tmp_path / "simulation.json"
    arguments = ["simulate", str(problem_path), str(result_path), "--steps", "20", "--noise", "0.01,0.1"]
    assert main([*arguments, "--link-delay", "3", "-o", str(simulation)]) == EXIT_OK
    exact = json.loads(simulation.read_text())["exact_steady_state_mse"]
    problem = parse_problem(paper_document("gb"))
    gains = Gains.from_document(result["gains"], problem)
    noise = problem.noise_of(NoiseSpec(process=0.01, measurement=0.1), [])
    figures = delay_figures(problem, gains, [3] * len(problem.edges), noise)
    assert list(exact.values()) == pytest.approx(figures.node_mse, rel=1e-9)
    assert main(["design", str(problem_path), "--link-delay", "-2", "-q"]) == EXIT_INVALID
    assert "options.link_delay" in capsys.readouterr().err


def test_simulate_takes_random_delays_and_design_refuses_those_it_could_not_verify(tmp_path, capsys):
    problem_path = write_json(tmp_path / "gb.json", paper_document("gb"))
    result_path = tmp_path / "design.json"
    assert main(["design", str(problem_path), "-q", "-o", str(result_path)]) == EXIT_OK
    law = '{"model": "random", "probabilities": [0.5, 0.5]}'
    simulation = tmp_path / "simulation.json"
    arguments = ["simulate", str(problem_path), str(result_path), "--steps", "20", "--noise", "0.01,0.1"]
    assert main([*arguments, "--link-delay", law, "-o", str(simulation)]) == EXIT_OK
    exact = json.loads(simulation.read_text())["exact_steady_state_mse"]
    problem = parse_problem(paper_document("gb"))
    gains = Gains.from_document(json.loads(result_path.read_text())["gains"], problem)
    noise = problem.noise_of(NoiseSpec(process=0.01, measurement=0.1), [])
    figures = random_delay_figures(problem, gains, [(0.5, 0.5)] * len(problem.edges), noise)
    assert list(exact.values()) == pytest.approx(figures.node_mse, rel=1e-9)
    too_long = '{"model": "random", "probabilities": [0.5, 0, 0, 0, 0, 0.5]}'  # 5 steps: 175 delayed states
    assert main(["design", str(problem_path), "--link-delay", too_long, "-q"]) == EXIT_INVALID
    assert "designs for random delays are verified up to 128" in capsys.readouterr().err
