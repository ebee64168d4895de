"""``dse gains``: a design's verified gains from a dse service, as JSON, .npz or .mat."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dse_cli.output import EXIT_OK, fail, write_json
from dse_cli.remote import GAINS_FORMATS, add_server_flags, client


def run(args: argparse.Namespace) -> int:
    suffix = Path(args.output).suffix.lower().lstrip(".") if args.output else ""
    format = args.format or (suffix if suffix in GAINS_FORMATS else "json")
    binary = format != "json"
    if binary and not args.output and sys.stdout.isatty():
        return fail(f"{format} is a binary file; give --output FILE, or redirect stdout")
    with client(args) as dse:
        if not binary:
            write_json(dse.gains(args.design_id), args.output)
            return EXIT_OK
        data = dse.gains(args.design_id, format=format)
    if args.output:
        Path(args.output).write_bytes(data)
        print(f"wrote {args.output} ({len(data)} bytes)", file=sys.stderr)
    else:
        sys.stdout.buffer.write(data)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    gains = commands.add_parser("gains", help="a design's verified gains from a dse service: JSON, .npz or .mat")
    gains.add_argument("design_id", type=int, metavar="ID")
    gains.add_argument("--format", choices=GAINS_FORMATS, help="json, npz or mat (default: from --output, else json)")
    gains.add_argument("--output", "-o", help="file to write (needed for npz and mat on a terminal)")
    add_server_flags(gains)
    gains.set_defaults(run=run)
