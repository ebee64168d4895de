"""``dse compare``: a design against the Kalman baselines on the same random draws."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dse_cli.inputs import add_monte_carlo_flags, load_gains, stochastic_values, validated_options
from dse_cli.output import EXIT_OK, number, write_bytes, write_json

if TYPE_CHECKING:
    from dse_engine import ComparisonResult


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
    print(summary_text(result))
    if args.output:
        write_json(result.model_dump(mode="json"), args.output)
        print(f"wrote {args.output}: the per-step RMSE of every estimator and the summary", file=sys.stderr)
    if args.plot:
        write_bytes(args.plot, comparison_plot(result, format="svg" if args.plot.endswith(".svg") else "png"))
    return EXIT_OK


def _final_rmse(rmse: dict[str, list[float | None]] | None) -> float | None:
    """Mean over nodes of the RMSE at the last step (None where a node's series ended early)."""
    if not rmse:
        return None
    last = [series[-1] for series in rmse.values() if series and series[-1] is not None]
    return sum(last) / len(last) if len(last) == len(rmse) else None


def summary_text(result: ComparisonResult) -> str:
    """One line per estimator: its status, the final RMSE, the steady-state MSE (mean and worst over nodes),
    and the ratios to the centralised Kalman filter and the information floor; the per-step series are in
    the JSON of ``-o``."""
    lines = [
        f"{'estimator':<22} {'status':<15} {'final RMSE':>10} {'mean MSE':>10} {'worst MSE':>10}"
        f" {'× centralised':>13} {'× floor':>8}"
    ]
    for row in result.summary:
        estimator = result.estimators[row.estimator]
        lines.append(
            f"{row.estimator:<22} {estimator.status:<15} {number(_final_rmse(estimator.rmse)):>10}"
            f" {number(row.mean_mse):>10} {number(row.worst_mse):>10} {number(row.ratio_to_centralized):>13}"
            f" {number(row.ratio_to_information_floor):>8}"
        )
    floor = result.information_floor
    lines.append(
        f"information floor: mean MSE {number(floor.mean)}"
        if floor.mean is not None
        else f"information floor: {floor.message or 'not computed'}"
    )
    return "\n".join(lines)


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
    compare_cmd.add_argument(
        "--output", "-o", help="write the JSON here: the per-step RMSE of every estimator (stdout has the summary)"
    )
    compare_cmd.set_defaults(run=run)
