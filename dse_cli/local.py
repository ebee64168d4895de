"""The engine's commands, run in this process: analyze, design, simulate, example.

Each command imports the numerics it runs (cvxpy, scipy, matplotlib) when it runs, so that building
the parser, and the remote commands, do not load them; at the top only light modules of the engine.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, get_args

from pydantic import ValidationError

from dse_cli.output import EXIT_OK, ending, print_iteration, write_bytes, write_json
from dse_engine.errors import FieldError, GainsError, ProblemError
from dse_engine.examples import PAPER_CASES, paper_document, paper_problem
from dse_engine.model.options import DesignOptions
from service.status import Status

if TYPE_CHECKING:
    from dse_engine import DesignResult, Gains, Problem, StochasticOptions


def read_result(path: str) -> DesignResult:
    """A RESULT.json (from ``dse design`` or ``dse submit --wait``); :class:`GainsError` names what is wrong."""
    from dse_engine import DesignResult
    from dse_engine.model.document import errors_from_validation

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
    from dse_engine import analyze, load_problem

    write_json(analyze(load_problem(args.problem)).to_dict(), args.output)
    return EXIT_OK


def cmd_design(args: argparse.Namespace) -> int:
    from dse_engine import design, load_problem

    problem = with_overrides(args, load_problem(args.problem))
    if args.plan:
        from dse_engine import plan

        ladder = plan(problem)
        if args.output:
            write_json(ladder.to_dict(), args.output)
        else:
            print(ladder.to_text())
        return EXIT_OK
    progress = None if args.quiet else (lambda record: print_iteration(record.to_dict()))
    result = design(problem, on_iteration=progress)
    code, closing = ending(Status.SUCCEEDED, result.outcome.value, result.message)
    print(f"{closing} ({result.seconds:.1f} s)", file=sys.stderr)
    write_json(result.to_document(), args.output)
    return code


def _stochastic_values(args: argparse.Namespace) -> dict[str, Any]:
    """The Monte Carlo flags as StochasticOptions fields (JSON for noise and per-edge loss)."""
    values: dict[str, Any] = {"runs": args.runs, "seed": args.seed}
    if args.noise:
        values["noise"] = json.loads(args.noise)
    if args.link_loss:
        values["link_loss"] = json.loads(args.link_loss)
    return values


def _options(model: type[StochasticOptions], values: dict[str, Any]) -> StochasticOptions:
    from dse_engine.model.document import errors_from_validation

    try:
        return model.model_validate(values)
    except ValidationError as error:
        raise ProblemError(errors_from_validation(error)) from None


def cmd_simulate(args: argparse.Namespace) -> int:
    from dse_engine import StochasticOptions, load_problem, simulate, simulate_stochastic
    from dse_engine.simulation.noisy_trajectories import stochastic_trajectories

    problem = load_problem(args.problem)
    gains = load_gains(problem, args.result)
    given = {
        "x0": json.loads(args.x0) if args.x0 else None,
        "xhat0": json.loads(args.xhat0) if args.xhat0 else None,
        "inputs": json.loads(args.input) if args.input else None,
    }
    options = _options(StochasticOptions, _stochastic_values(args))
    lossy = options.link_loss if isinstance(options.link_loss, float | int) else any(options.link_loss.values())
    if options.noise is None and problem.noise is None and not lossy and options.runs == 1:
        simulation = simulate(problem, gains, args.steps, seed=args.seed, trajectories=args.trajectories, **given)
        note, document = simulation.precision_note, simulation.to_dict()
    else:
        statistics = simulate_stochastic(problem, gains, args.steps, options, **given)
        document = statistics.model_dump(mode="json")
        note = statistics.precision_note
        if args.trajectories:
            trajectories = stochastic_trajectories(problem, gains, args.steps, options, **given)
            document["trajectories"] = trajectories.to_dict()
            note = note or trajectories.precision_note
    if note:
        print(f"note: {note}", file=sys.stderr)
    write_json(document, args.output)
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from dse_engine import ComparisonOptions, compare, comparison_plot, load_problem
    from dse_engine.baselines.comparison import BUILT_IN

    problem = load_problem(args.problem)
    gain_sets = {"design": load_gains(problem, args.result)}
    for path in args.also:
        gain_sets[f"design:{Path(path).stem}"] = load_gains(problem, path)
    values = {**_stochastic_values(args), "steps": args.steps, "consensus_gain": args.consensus_gain}
    if args.estimators:
        values["estimators"] = args.estimators.split(",")
    elif args.also:
        values["estimators"] = ["design", *(name for name in gain_sets if name != "design"), *BUILT_IN]
    result = compare(problem, gain_sets, _options(ComparisonOptions, values))
    for row in result.summary:
        mean = "—" if row.mean_mse is None else f"{row.mean_mse:.4g}"
        ratio = "—" if row.ratio_to_centralized is None else f"{row.ratio_to_centralized:.4g}"
        status = result.estimators[row.estimator].status
        print(f"{row.estimator:<22} {status:<15} mean MSE {mean:>12}  × centralised {ratio:>10}", file=sys.stderr)
    write_json(result.model_dump(mode="json"), args.output)
    if args.plot:
        write_bytes(args.plot, comparison_plot(result, format="svg" if args.plot.endswith(".svg") else "png"))
    return EXIT_OK


def cmd_example(args: argparse.Namespace) -> int:
    from dse_engine import analyze, design, simulate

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


def _add_monte_carlo_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--runs", type=int, default=1, help="Monte Carlo runs (default 1)")
    command.add_argument(
        "--noise", help='covariances as JSON, e.g. \'{"process": 0.01, "measurement": 0.1}\' (default: options.noise)'
    )
    command.add_argument("--link-loss", help='loss probability per message: 0.01, or JSON {"1->2": 0.05}')


def option_choices(name: str) -> list[str]:
    """The values DesignOptions accepts for option ``name``, so that the flags cannot drift from the engine."""
    return list(get_args(DesignOptions.model_fields[name].annotation))


def _add_method_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--start", choices=option_choices("start"), help="override options.start ('lmi' is the paper's start)"
    )
    command.add_argument("--lyapunov", choices=option_choices("lyapunov"), help="override options.lyapunov")
    command.add_argument("--objective", choices=option_choices("objective"), help="override options.objective")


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
    design_cmd.add_argument(
        "--plan", action="store_true", help="print the programs the design would try, in order, and solve nothing"
    )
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
    _add_monte_carlo_flags(simulate_cmd)
    simulate_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    simulate_cmd.set_defaults(run=cmd_simulate)

    compare_cmd = commands.add_parser(
        "compare", help="the design against the centralised, local and consensus Kalman filters, same noise draws"
    )
    compare_cmd.add_argument("problem", help="problem document (JSON)")
    compare_cmd.add_argument("result", help="RESULT.json of the design")
    compare_cmd.add_argument("also", nargs="*", help="more RESULT.json files of the same problem, as design:<name>")
    compare_cmd.add_argument("--steps", type=int, default=1000, help="steps of every run (default 1000)")
    compare_cmd.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    compare_cmd.add_argument(
        "--estimators",
        help="comma-separated: design, centralized_kalman, local_kalman, kalman_consensus, design:<name>",
    )
    compare_cmd.add_argument("--consensus-gain", type=float, help="ε of the Kalman consensus filter")
    _add_monte_carlo_flags(compare_cmd)
    compare_cmd.add_argument("--plot", help="also draw RMSE against time here (.png or .svg)")
    compare_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    compare_cmd.set_defaults(run=cmd_compare)

    example_cmd = commands.add_parser("example", help="the paper's simulation example")
    example_cmd.add_argument("name", choices=["paper"], help="which example")
    example_cmd.add_argument("--case", choices=[*PAPER_CASES, "all"], default="all")
    example_cmd.add_argument("--steps", type=int, default=60, help="simulation steps for the summary")
    example_cmd.add_argument("--write-dir", help="write the example problem files here and stop")
    example_cmd.add_argument("--output", "-o", help="write the summary JSON here instead of stdout")
    _add_method_flags(example_cmd)
    example_cmd.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    example_cmd.set_defaults(run=cmd_example)
