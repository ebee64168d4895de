"""``dse plot`` and ``dse export``: pictures and MATLAB/NumPy files of a design.

Both read a RESULT.json, or with ``--design ID`` fetch from a running service;
the file format follows the extension of ``--output`` unless ``--format`` says otherwise.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import dse_engine
from dse_cli.local import load_gains, read_result
from dse_cli.output import fail, write_bytes
from dse_cli.remote import add_server_flags, client
from dse_engine.io.plot_sizes import DEFAULT_DPI, DEFAULT_HEIGHT, DEFAULT_WIDTH, DPI_RANGE, FORMATS, PIXEL_RANGE

# Each format and the engine's function that writes it, by name: dse_engine imports it (and scipy) on first use.
EXPORT_FORMATS = {"mat": "gains_to_mat", "npz": "gains_to_npz"}


def _chosen_format(output: str, given: str | None, choices: tuple[str, ...]) -> str | None:
    """``given``, else the extension of ``output`` when it is one of ``choices``."""
    if given is not None:
        return given
    suffix = Path(output).suffix.lower().lstrip(".")
    return suffix if suffix in choices else None


def _in_range(low: float, high: float, kind: type[int] | type[float]) -> Callable[[str], float]:
    """An argparse ``type`` that parses ``kind`` and refuses values outside [low, high]."""

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got '{text}'"
            ) from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be between {low} and {high}, got {value}")
        return value

    return parse


def _source_error(args: argparse.Namespace, needs_problem: bool) -> str | None:
    """Exactly one of the files and --design must say where the design comes from."""
    local = args.result is not None and (args.problem is not None or not needs_problem)
    if args.design is not None and (args.result is not None or getattr(args, "problem", None) is not None):
        return "give either the files or --design ID, not both"
    if args.design is None and not local:
        files = "PROBLEM.json RESULT.json" if needs_problem else "RESULT.json"
        return f"give {files}, or --design ID to draw a design of a running service"
    return None


def cmd_plot_convergence(args: argparse.Namespace) -> int:
    format = _chosen_format(args.output, args.format, FORMATS)
    if format is None:
        return fail(f"--output {args.output} must end in .png or .svg, or give --format")
    args.problem = None
    if problem := _source_error(args, needs_problem=False):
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


def cmd_plot_errors(args: argparse.Namespace) -> int:
    format = _chosen_format(args.output, args.format, FORMATS)
    if format is None:
        return fail(f"--output {args.output} must end in .png or .svg, or give --format")
    if problem := _source_error(args, needs_problem=True):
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


def cmd_export(args: argparse.Namespace) -> int:
    format = _chosen_format(args.output, args.format, tuple(EXPORT_FORMATS))
    if format is None:
        return fail(f"--output {args.output} must end in .mat or .npz, or give --format")
    from dse_engine import load_problem

    problem = load_problem(args.problem)
    write = getattr(dse_engine, EXPORT_FORMATS[format])
    return write_bytes(args.output, write(problem, load_gains(problem, args.result)))


def _add_picture_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--output", "-o", required=True, help="image file to write, .png or .svg")
    command.add_argument("--format", choices=FORMATS, help="png or svg (default: from the --output extension)")
    low, high = PIXEL_RANGE
    pixels = f"pixels, {low}..{high}"
    for name, default in (("--width", DEFAULT_WIDTH), ("--height", DEFAULT_HEIGHT)):
        command.add_argument(
            name, type=_in_range(low, high, int), default=default, help=f"{pixels} (default {default})"
        )
    command.add_argument(
        "--dpi",
        type=_in_range(*DPI_RANGE, float),
        default=DEFAULT_DPI,
        help=f"resolution in dots per inch (default {DEFAULT_DPI}; files only)",
    )
    command.add_argument("--design", type=int, metavar="ID", help="draw design ID of a running service instead")
    add_server_flags(command)


def add_commands(commands: argparse._SubParsersAction) -> None:
    plot = commands.add_parser("plot", help="draw a design's convergence or its estimation errors (PNG or SVG)")
    kinds = plot.add_subparsers(dest="plot", required=True)

    convergence = kinds.add_parser("convergence", help="each history row's objective and ‖Q_k P_k − I‖, log scale")
    convergence.add_argument("result", nargs="?", help="RESULT.json written by `dse design`")
    _add_picture_flags(convergence)
    convergence.set_defaults(run=cmd_plot_convergence)

    errors = kinds.add_parser("errors", help="‖x(t) − x̂_i(t)‖ of every node over time, log scale (paper Fig. 3)")
    errors.add_argument("problem", nargs="?", help="problem document (JSON)")
    errors.add_argument("result", nargs="?", help="RESULT.json written by `dse design`")
    errors.add_argument("--steps", type=int, default=50, help="number of steps T (default 50)")
    errors.add_argument("--seed", type=int, default=0, help="seed for x(0) and x̂_i(0) (default 0)")
    _add_picture_flags(errors)
    errors.set_defaults(run=cmd_plot_errors)

    export = commands.add_parser("export", help="write a design's gains as a MATLAB .mat or NumPy .npz file")
    export.add_argument("problem", help="problem document (JSON)")
    export.add_argument("result", help="RESULT.json written by `dse design`")
    export.add_argument("--output", "-o", required=True, help="file to write, .mat or .npz")
    export.add_argument("--format", choices=list(EXPORT_FORMATS), help="mat or npz (default: from the extension)")
    export.set_defaults(run=cmd_export)
