"""``dse export``: a design's gains as a MATLAB .mat or NumPy .npz file."""

from __future__ import annotations

import argparse

import dse_engine
from dse_cli.files import EXPORT_FORMATS, chosen_format
from dse_cli.inputs import load_gains
from dse_cli.output import fail, write_bytes


def run(args: argparse.Namespace) -> int:
    format = chosen_format(args.output, args.format, tuple(EXPORT_FORMATS))
    if format is None:
        return fail(f"--output {args.output} must end in .mat or .npz, or give --format")
    from dse_engine import load_problem

    problem = load_problem(args.problem)
    write = getattr(dse_engine, EXPORT_FORMATS[format])
    return write_bytes(args.output, write(problem, load_gains(problem, args.result)))


def add_command(commands: argparse._SubParsersAction) -> None:
    export = commands.add_parser("export", help="write a design's gains as a MATLAB .mat or NumPy .npz file")
    export.add_argument("problem", help="problem document (JSON)")
    export.add_argument("result", help="RESULT.json written by `dse design`")
    export.add_argument("--output", "-o", required=True, help="file to write, .mat or .npz")
    export.add_argument("--format", choices=list(EXPORT_FORMATS), help="mat or npz (default: from the extension)")
    export.set_defaults(run=run)
