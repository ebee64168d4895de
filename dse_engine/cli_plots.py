"""``dse plot`` and ``dse export``: pictures and MATLAB/NumPy files of a finished design.

Registered on the parser by :func:`dse_engine.cli.build_parser`; the file format
follows the extension of ``--output`` unless ``--format`` says otherwise.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

from dse_engine.cli import EXIT_INVALID, EXIT_OK, load_gains, read_result
from dse_engine.document import load_problem
from dse_engine.exports import gains_to_mat, gains_to_npz
from dse_engine.plots import (
    DEFAULT_DPI,
    DEFAULT_HEIGHT,
    DEFAULT_WIDTH,
    DPI_RANGE,
    FORMATS,
    PIXEL_RANGE,
    convergence_plot,
    error_plot,
)
from dse_engine.result import IterationRecord
from dse_engine.simulation import simulate

EXPORT_FORMATS = {"mat": gains_to_mat, "npz": gains_to_npz}


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return EXIT_INVALID


def _chosen_format(output: str, given: str | None, choices: tuple[str, ...]) -> str | None:
    """``given``, else the extension of ``output`` when it is one of ``choices``."""
    if given is not None:
        return given
    suffix = Path(output).suffix.lower().lstrip(".")
    return suffix if suffix in choices else None


def _write(output: str, data: bytes) -> int:
    Path(output).write_bytes(data)
    print(f"wrote {output} ({len(data)} bytes)", file=sys.stderr)
    return EXIT_OK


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


def _history(result: dict[str, Any]) -> list[IterationRecord]:
    """The history rows of a RESULT.json as records; :class:`ValueError` names a row that lacks a field."""
    names = [field.name for field in fields(IterationRecord)]
    records = []
    for k, row in enumerate(result.get("history") or []):
        missing = [name for name in names if name not in row]
        if missing:
            raise ValueError(f"history[{k}] lacks {', '.join(missing)}")
        records.append(IterationRecord(**{name: row[name] for name in names}))
    return records


def cmd_plot_convergence(args: argparse.Namespace) -> int:
    format = _chosen_format(args.output, args.format, FORMATS)
    if format is None:
        return _fail(f"--output {args.output} must end in .png or .svg, or give --format")
    result = read_result(args.result)
    try:
        history = _history(result)
    except ValueError as error:
        return _fail(f"{args.result}: {error}")
    if not history:
        return _fail(f"{args.result} has no iteration history to plot (outcome: {result.get('outcome')})")
    lower_bound = result.get("objective_lower_bound")
    if lower_bound is None and any(record.objective is not None for record in history):
        return _fail(f"{args.result} has no objective_lower_bound (2N·n_x)")
    image = convergence_plot(history, lower_bound, format=format, width=args.width, height=args.height, dpi=args.dpi)
    return _write(args.output, image)


def cmd_plot_errors(args: argparse.Namespace) -> int:
    format = _chosen_format(args.output, args.format, FORMATS)
    if format is None:
        return _fail(f"--output {args.output} must end in .png or .svg, or give --format")
    problem = load_problem(args.problem)
    simulation = simulate(problem, load_gains(problem, args.result), args.steps, seed=args.seed)
    image = error_plot(simulation, format=format, width=args.width, height=args.height, dpi=args.dpi)
    return _write(args.output, image)


def cmd_export(args: argparse.Namespace) -> int:
    format = _chosen_format(args.output, args.format, tuple(EXPORT_FORMATS))
    if format is None:
        return _fail(f"--output {args.output} must end in .mat or .npz, or give --format")
    problem = load_problem(args.problem)
    gains = load_gains(problem, args.result)
    try:
        data = EXPORT_FORMATS[format](problem, gains)
    except ValueError as error:  # node ids that collide as MATLAB variable names
        return _fail(str(error))
    return _write(args.output, data)


def _add_picture_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--output", "-o", required=True, help="image file to write, .png or .svg")
    command.add_argument("--format", choices=FORMATS, help="png or svg (default: from the --output extension)")
    low, high = PIXEL_RANGE
    pixels = f"pixels, {low}..{high}"
    command.add_argument(
        "--width",
        type=_in_range(low, high, int),
        default=DEFAULT_WIDTH,
        help=f"{pixels} (default {DEFAULT_WIDTH})",
    )
    command.add_argument(
        "--height",
        type=_in_range(low, high, int),
        default=DEFAULT_HEIGHT,
        help=f"{pixels} (default {DEFAULT_HEIGHT})",
    )
    command.add_argument(
        "--dpi",
        type=_in_range(*DPI_RANGE, float),
        default=DEFAULT_DPI,
        help=f"resolution in dots per inch (default {DEFAULT_DPI})",
    )


def add_plot_commands(commands: argparse._SubParsersAction) -> None:
    """``dse plot convergence`` and ``dse plot errors``."""
    plot = commands.add_parser("plot", help="draw a design's convergence or its estimation errors (PNG or SVG)")
    kinds = plot.add_subparsers(dest="plot", required=True)

    convergence = kinds.add_parser("convergence", help="J_k − 2N·n_x and ‖Q_k P_k − I‖ per iteration, log scale")
    convergence.add_argument("result", help="RESULT.json written by `dse design`")
    _add_picture_flags(convergence)
    convergence.set_defaults(run=cmd_plot_convergence)

    errors = kinds.add_parser("errors", help="‖x(t) − x̂_i(t)‖ of every node over time, log scale (paper Fig. 3)")
    errors.add_argument("problem", help="problem document (JSON)")
    errors.add_argument("result", help="RESULT.json written by `dse design`")
    errors.add_argument("--steps", type=int, default=50, help="number of steps T (default 50)")
    errors.add_argument("--seed", type=int, default=0, help="seed for x(0) and x̂_i(0) (default 0)")
    _add_picture_flags(errors)
    errors.set_defaults(run=cmd_plot_errors)


def add_export_command(commands: argparse._SubParsersAction) -> None:
    """``dse export``: the gains, S, A, B and C_i as a MATLAB .mat or NumPy .npz file."""
    export = commands.add_parser("export", help="write a design's gains as a MATLAB .mat or NumPy .npz file")
    export.add_argument("problem", help="problem document (JSON)")
    export.add_argument("result", help="RESULT.json written by `dse design`")
    export.add_argument("--output", "-o", required=True, help="file to write, .mat or .npz")
    export.add_argument("--format", choices=list(EXPORT_FORMATS), help="mat or npz (default: from the extension)")
    export.set_defaults(run=cmd_export)
