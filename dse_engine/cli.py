"""The ``dse`` command line: analyze, design, simulate, plot, export, and the paper's example.

Exit codes: 0 success (for ``design``: verified gains found), 1 the design ran
but found no verified gains, 2 invalid input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dse_engine.algorithm import design
from dse_engine.analysis import analyze
from dse_engine.document import load_problem
from dse_engine.errors import GainsError, ProblemError
from dse_engine.examples import PAPER_CASES, paper_document, paper_problem
from dse_engine.gains import Gains
from dse_engine.problem import Problem
from dse_engine.result import IterationRecord
from dse_engine.simulation import simulate

EXIT_OK, EXIT_NOT_FOUND, EXIT_INVALID = 0, 1, 2


def _emit(data: dict[str, Any], output: str | None) -> None:
    text = json.dumps(data, indent=2, ensure_ascii=False) + "\n"
    if output:
        Path(output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)


def _progress(record: IterationRecord) -> None:
    objective = "—" if record.objective is None else f"{record.objective:.6g}"
    print(
        f"iteration {record.index:3d}  J = {objective:>10}  ‖QP−I‖ = {record.complementarity_gap:.3e}"
        f"  ρ(S) = {record.spectral_radius:.6f}  λmax(SᵀQS−Q) = {record.nmi_max_eigenvalue:+.3e}"
        f"  {record.solver_status}  {record.seconds:.2f} s",
        file=sys.stderr,
        flush=True,
    )


def _options_from(args: argparse.Namespace, problem: Problem) -> Problem:
    overrides = {
        key: value
        for key, value in (
            ("max_iterations", getattr(args, "max_iterations", None)),
            ("tolerance", getattr(args, "tolerance", None)),
            ("margin", getattr(args, "margin", None)),
            ("start", args.start),
            ("lyapunov", args.lyapunov),
        )
        if value is not None
    }
    if not overrides:
        return problem
    options = problem.options.model_validate({**problem.options.model_dump(), **overrides})
    return problem.with_options(options)


def cmd_analyze(args: argparse.Namespace) -> int:
    problem = load_problem(args.problem)
    _emit(analyze(problem).to_dict(), args.output)
    return EXIT_OK


def cmd_design(args: argparse.Namespace) -> int:
    problem = _options_from(args, load_problem(args.problem))
    result = design(problem, on_iteration=None if args.quiet else _progress)
    print(f"{result.outcome.value}: {result.message} ({result.seconds:.1f} s)", file=sys.stderr)
    _emit(result.to_document(problem), args.output)
    return EXIT_OK if result.feasible else EXIT_NOT_FOUND


def read_result(path: str) -> dict[str, Any]:
    """A RESULT.json written by ``dse design``, as a dict."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def load_gains(problem: Problem, path: str) -> Gains:
    """The gains in a RESULT.json, checked against ``problem``; :class:`GainsError` when it has none."""
    result = read_result(path)
    if "gains" not in result:
        raise GainsError(f"{path} has no gains (outcome: {result.get('outcome')})")
    return Gains.from_document(result["gains"], problem)


def cmd_simulate(args: argparse.Namespace) -> int:
    problem = load_problem(args.problem)
    gains = load_gains(problem, args.result)
    simulation = simulate(
        problem,
        gains,
        args.steps,
        x0=json.loads(args.x0) if args.x0 else None,
        xhat0=json.loads(args.xhat0) if args.xhat0 else None,
        inputs=json.loads(args.input) if args.input else None,
        seed=args.seed,
        trajectories=args.trajectories,
    )
    if simulation.precision_note:
        print(f"note: {simulation.precision_note}", file=sys.stderr)
    _emit(simulation.to_dict(), args.output)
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
        problem = _options_from(args, paper_problem(case))
        analysis = analyze(problem)
        print(f"== paper case {case}", file=sys.stderr)
        for finding in analysis.findings:
            print(f"   {finding}", file=sys.stderr)
        result = design(problem, on_iteration=None if args.quiet else _progress)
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
    _emit({"paper_example": summary}, args.output)
    return EXIT_OK


def _add_method_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--start", choices=["block_diagonal", "lmi"], help="override options.start ('lmi' is the paper's start)"
    )
    command.add_argument("--lyapunov", choices=["full", "block_diagonal"], help="override options.lyapunov")


def build_parser(extend: Callable[[Any], None] | None = None) -> argparse.ArgumentParser:
    """The ``dse`` parser; ``extend`` receives its subcommand group to add commands of its own."""
    parser = argparse.ArgumentParser(prog="dse", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)

    analyze_cmd = commands.add_parser("analyze", help="check the paper's assumptions; prints JSON")
    analyze_cmd.add_argument("problem", help="problem document (JSON)")
    analyze_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    analyze_cmd.set_defaults(run=cmd_analyze)

    design_cmd = commands.add_parser("design", help="run Algorithm 1; progress on stderr")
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
    simulate_cmd.add_argument("result", help="RESULT.json written by `dse design`")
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

    # Imported here because those commands use this module's helpers.
    from dse_engine.cli_plots import add_export_command, add_plot_commands

    add_plot_commands(commands)
    add_export_command(commands)
    if extend is not None:
        extend(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except ProblemError as error:
        for item in error.errors:
            print(f"error: {item}", file=sys.stderr)
        return EXIT_INVALID
    except (GainsError, OSError, json.JSONDecodeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_INVALID


if __name__ == "__main__":
    sys.exit(main())
