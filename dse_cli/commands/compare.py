"""``dse compare``: a design against the Kalman baselines on the same random draws."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dse_cli.inputs import add_monte_carlo_flags, load_gains, stochastic_values, validated_options
from dse_cli.output import EXIT_OK, write_bytes, write_json


def run(args: argparse.Namespace) -> int:
    from dse_engine import ComparisonOptions, compare, comparison_plot, load_problem
    from dse_engine.baselines.comparison import BUILT_IN

    problem = load_problem(args.problem)
    gain_sets = {"design": load_gains(problem, args.result)}
    for path in args.also:
        gain_sets[f"design:{Path(path).stem}"] = load_gains(problem, path)
    values = {**stochastic_values(args), "steps": args.steps, "consensus_gain": args.consensus_gain}
    if args.estimators:
        values["estimators"] = args.estimators.split(",")
    elif args.also:
        values["estimators"] = ["design", *(name for name in gain_sets if name != "design"), *BUILT_IN]
    result = compare(problem, gain_sets, validated_options(ComparisonOptions, values))
    for row in result.summary:
        mean = "—" if row.mean_mse is None else f"{row.mean_mse:.4g}"
        ratio = "—" if row.ratio_to_centralized is None else f"{row.ratio_to_centralized:.4g}"
        status = result.estimators[row.estimator].status
        print(f"{row.estimator:<22} {status:<15} mean MSE {mean:>12}  × centralised {ratio:>10}", file=sys.stderr)
    write_json(result.model_dump(mode="json"), args.output)
    if args.plot:
        write_bytes(args.plot, comparison_plot(result, format="svg" if args.plot.endswith(".svg") else "png"))
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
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
    add_monte_carlo_flags(compare_cmd)
    compare_cmd.add_argument("--plot", help="also draw RMSE against time here (.png or .svg)")
    compare_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    compare_cmd.set_defaults(run=run)
