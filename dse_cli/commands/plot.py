"""``dse plot convergence|errors``: a design's convergence or its estimation errors, PNG or SVG, from files or
from a running service."""

from __future__ import annotations

import argparse

from dse_cli.files import add_picture_flags, chosen_format, source_error
from dse_cli.inputs import load_gains, read_result
from dse_cli.output import fail, write_bytes
from dse_cli.remote import client
from dse_engine.io.plot_sizes import FORMATS


def run_convergence(args: argparse.Namespace) -> int:
    format = chosen_format(args.output, args.format, FORMATS)
    if format is None:
        return fail(f"--output {args.output} must end in .png or .svg, or give --format")
    args.problem = None
    if problem := source_error(args, needs_problem=False):
        return fail(problem)
    if args.design is not None:
        with client(args) as dse:
            image = dse.convergence_plot(args.design, format=format, width=args.width, height=args.height)
        return write_bytes(args.output, image)
    from dse_engine import convergence_plot

    result = read_result(args.result)
    if not result.history:
        return fail(f"{args.result} has no iteration history to plot (outcome: {result.outcome.value})")
    image = convergence_plot(result, format=format, width=args.width, height=args.height, dpi=args.dpi)
    return write_bytes(args.output, image)


def run_errors(args: argparse.Namespace) -> int:
    format = chosen_format(args.output, args.format, FORMATS)
    if format is None:
        return fail(f"--output {args.output} must end in .png or .svg, or give --format")
    if problem := source_error(args, needs_problem=True):
        return fail(problem)
    if args.design is not None:
        with client(args) as dse:
            image = dse.error_plot(
                args.design, steps=args.steps, seed=args.seed, format=format, width=args.width, height=args.height
            )
        return write_bytes(args.output, image)
    from dse_engine import error_plot, load_problem, simulate

    problem = load_problem(args.problem)
    simulation = simulate(problem, load_gains(problem, args.result), args.steps, seed=args.seed)
    image = error_plot(simulation, format=format, width=args.width, height=args.height, dpi=args.dpi)
    return write_bytes(args.output, image)


def add_command(commands: argparse._SubParsersAction) -> None:
    plot = commands.add_parser("plot", help="draw a design's convergence or its estimation errors (PNG or SVG)")
    kinds = plot.add_subparsers(dest="plot", required=True)

    convergence = kinds.add_parser(
        "convergence", help="the design's history: ρ(S), each row's objective, ‖Q_k P_k − I‖ of CCL steps"
    )
    convergence.add_argument("result", nargs="?", help="RESULT.json written by `dse design`")
    add_picture_flags(convergence)
    convergence.set_defaults(run=run_convergence)

    errors = kinds.add_parser("errors", help="‖x(t) − x̂_i(t)‖ of every node over time, log scale (paper Fig. 3)")
    errors.add_argument("problem", nargs="?", help="problem document (JSON)")
    errors.add_argument("result", nargs="?", help="RESULT.json written by `dse design`")
    errors.add_argument("--steps", type=int, default=50, help="number of steps T (default 50)")
    errors.add_argument("--seed", type=int, default=0, help="seed for x(0) and x̂_i(0) (default 0)")
    add_picture_flags(errors)
    errors.set_defaults(run=run_errors)
