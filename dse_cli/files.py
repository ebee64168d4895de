"""File formats and picture flags shared by ``dse plot`` and ``dse export``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from dse_cli.remote import add_server_flags
from dse_engine.io.plot_sizes import DEFAULT_DPI, DEFAULT_HEIGHT, DEFAULT_WIDTH, DPI_RANGE, FORMATS, PIXEL_RANGE

# Each format and the engine's function that writes it, by name: dse_engine imports it (and scipy) on first use.
EXPORT_FORMATS = {"mat": "gains_to_mat", "npz": "gains_to_npz"}


def chosen_format(output: str, given: str | None, choices: tuple[str, ...]) -> str | None:
    """``given``, else the extension of ``output`` when it is one of ``choices``."""
    if given is not None:
        return given
    suffix = Path(output).suffix.lower().lstrip(".")
    return suffix if suffix in choices else None


def in_range(low: float, high: float, kind: type[int] | type[float]) -> Callable[[str], float]:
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


def source_error(args: argparse.Namespace, needs_problem: bool) -> str | None:
    """Exactly one of the files and --design must say where the design comes from."""
    local = args.result is not None and (args.problem is not None or not needs_problem)
    if args.design is not None and (args.result is not None or getattr(args, "problem", None) is not None):
        return "give either the files or --design ID, not both"
    if args.design is None and not local:
        files = "PROBLEM.json RESULT.json" if needs_problem else "RESULT.json"
        return f"give {files}, or --design ID to draw a design of a running service"
    return None


def add_picture_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--output", "-o", required=True, help="image file to write, .png or .svg")
    command.add_argument("--format", choices=FORMATS, help="png or svg (default: from the --output extension)")
    low, high = PIXEL_RANGE
    pixels = f"pixels, {low}..{high}"
    for name, default in (("--width", DEFAULT_WIDTH), ("--height", DEFAULT_HEIGHT)):
        command.add_argument(name, type=in_range(low, high, int), default=default, help=f"{pixels} (default {default})")
    command.add_argument(
        "--dpi",
        type=in_range(*DPI_RANGE, float),
        default=DEFAULT_DPI,
        help=f"resolution in dots per inch (default {DEFAULT_DPI}; files only)",
    )
    command.add_argument("--design", type=int, metavar="ID", help="draw design ID of a running service instead")
    add_server_flags(command)
