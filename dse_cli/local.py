"""The engine's commands, run in this process: analyze, design, simulate, example."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from dse_cli.output import EXIT_OK, ending, print_iteration, write_json
from dse_engine import (
    DesignResult,
    FieldError,
    Gains,
    GainsError,
    Problem,
    analyze,
    design,
    load_problem,
    paper_document,
    paper_problem,
    simulate,
)
from dse_engine.document import errors_from_validation
from dse_engine.examples import PAPER_CASES


def read_result(path: str) -> DesignResult:
    """A RESULT.json (from ``dse design`` or ``dse submit --wait``); :class:`GainsError` names what is wrong."""
    try:
        return DesignResult.model_validate_json(Path(path).read_bytes())
    except ValidationError as error:
        problems = errors_from_validation(error)
        raise GainsError([FieldError(item.field, f"{item.message} (in {path})") for item in problems]) from None


def load_gains(problem: Problem, path: str) -> Gains:
    """The gains in a RESULT.json, checked against ``problem``; :class:`GainsError` when it has none."""
    result = read_result(path)
    if result.gains is None:
        raise GainsError(f"{path} has no gains (outcome: {result.outcome.value})")
    return result.gains.to_gains(problem)


def with_overrides(args: argparse.Namespace, problem: Problem) -> Problem:
    """``problem`` with the options given as flags."""
    overrides = {
        key: value
        for key in ("max_iterations", "tolerance", "margin", "start", "lyapunov", "objective", "weights")
        if (value := getattr(args, key, None)) is not None
    }
    if not overrides:
        return problem
    options = problem.options.model_validate({**problem.options.model_dump(), **overrides})
    return problem.with_options(options)


def cmd_analyze(args: argparse.Namespace) -> int:
    write_json(analyze(load_problem(args.problem)).to_dict(), args.output)
    return EXIT_OK


def cmd_design(args: argparse.Namespace) -> int:
    problem = with_overrides(args, load_problem(args.problem))
    progress = None if args.quiet else (lambda record: print_iteration(record.to_dict()))
    result = design(problem, on_iteration=progress)
    code, closing = ending("succeeded", result.outcome.value, result.message)
    print(f"{closing} ({result.seconds:.1f} s)", file=sys.stderr)
    write_json(result.to_document(), args.output)
    return code


def cmd_simulate(args: argparse.Namespace) -> int:
    problem = load_problem(args.problem)
    simulation = simulate(
        problem,
        load_gains(problem, args.result),
        args.steps,
        x0=json.loads(args.x0) if args.x0 else None,
        xhat0=json.loads(args.xhat0) if args.xhat0 else None,
        inputs=json.loads(args.input) if args.input else None,
        seed=args.seed,
        trajectories=args.trajectories,
    )
    if simulation.precision_note:
        print(f"note: {simulation.precision_note}", file=sys.stderr)
    write_json(simulation.to_dict(), args.output)
    return EXIT_OK


def cmd_example(args: argparse.Namespace) -> int:
    cases = list(PAPER_CASES) if args.case == "all" else [args.case]
    if args.write_dir:
        directory = Path(args.write_dir)
        directory.mkdir(parents=True, exist_ok=True)
        for case in cases:
            path = directory / PAPER_CASES[case]
            path.write_text(json.dumps(paper_document(case), indent=1) + "\n", encoding="utf-8")
            print(path)
        return EXIT_OK
    summary = []
    for case in cases:
        problem = with_overrides(args, paper_problem(case))
        analysis = analyze(problem)
        print(f"== paper case {case}", file=sys.stderr)
        for finding in analysis.findings:
            print(f"   {finding}", file=sys.stderr)
        result = design(problem, on_iteration=None if args.quiet else lambda r: print_iteration(r.to_dict()))
        row: dict[str, Any] = {
            "case": case,
            "marginally_jointly_detectable": analysis.marginally_jointly_detectable,
            "minimal_strong_digraph": analysis.minimal_strong_digraph,
            "outcome": result.outcome.value,
            "message": result.message,
            "iterations": result.iterations,
            "seconds": round(result.seconds, 2),
        }
        if result.verification is not None:
            row["spectral_radius"] = result.verification.spectral_radius
        if result.gains is not None:
            norms = simulate(problem, result.gains, args.steps, seed=0).error_norms
            row[f"max_error_norm_at_step_{args.steps}"] = float(norms[-1].max())
        print(f"   {result.outcome.value}: {result.message} ({result.seconds:.1f} s)", file=sys.stderr)
        summary.append(row)
    write_json({"paper_example": summary}, args.output)
    return EXIT_OK


def _add_method_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--start", choices=["block_diagonal", "lmi"], help="override options.start ('lmi' is the paper's start)"
    )
    command.add_argument("--lyapunov", choices=["auto", "full", "block_diagonal"], help="override options.lyapunov")
    command.add_argument(
        "--objective", choices=["feasible", "fastest", "min_variance"], help="override options.objective"
    )


def add_commands(commands: argparse._SubParsersAction) -> None:
    analyze_cmd = commands.add_parser("analyze", help="check the paper's assumptions; prints JSON")
    analyze_cmd.add_argument("problem", help="problem document (JSON)")
    analyze_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    analyze_cmd.set_defaults(run=cmd_analyze)

    design_cmd = commands.add_parser("design", help="design and verify observer gains; progress on stderr")
    design_cmd.add_argument("problem", help="problem document (JSON)")
    design_cmd.add_argument("--output", "-o", help="write RESULT.json here instead of stdout")
    design_cmd.add_argument("--max-iterations", type=int, help="override options.max_iterations")
    design_cmd.add_argument("--tolerance", type=float, help="override options.tolerance")
    design_cmd.add_argument("--margin", type=float, help="override options.margin")
    _add_method_flags(design_cmd)
    design_cmd.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    design_cmd.set_defaults(run=cmd_design)

    simulate_cmd = commands.add_parser("simulate", help="simulate the observers of a design")
    simulate_cmd.add_argument("problem", help="problem document (JSON)")
    simulate_cmd.add_argument("result", help="RESULT.json written by `dse design` or `dse submit --wait`")
    simulate_cmd.add_argument("--steps", type=int, default=50, help="number of steps T (default 50)")
    simulate_cmd.add_argument("--seed", type=int, default=0, help="seed for x(0) and x̂_i(0) (default 0)")
    simulate_cmd.add_argument("--x0", help="x(0) as a JSON list")
    simulate_cmd.add_argument("--xhat0", help="x̂_i(0) as a JSON list (one vector, or one per node)")
    simulate_cmd.add_argument("--input", help="u as a JSON list (constant) or list of lists (per step)")
    simulate_cmd.add_argument("--trajectories", action="store_true", help="also return x(t) and x̂_i(t)")
    simulate_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    simulate_cmd.set_defaults(run=cmd_simulate)

    example_cmd = commands.add_parser("example", help="the paper's simulation example")
    example_cmd.add_argument("name", choices=["paper"], help="which example")
    example_cmd.add_argument("--case", choices=[*PAPER_CASES, "all"], default="all")
    example_cmd.add_argument("--steps", type=int, default=60, help="simulation steps for the summary")
    example_cmd.add_argument("--write-dir", help="write the example problem files here and stop")
    example_cmd.add_argument("--output", "-o", help="write the summary JSON here instead of stdout")
    _add_method_flags(example_cmd)
    example_cmd.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    example_cmd.set_defaults(run=cmd_example)
