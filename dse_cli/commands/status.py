"""``dse status``: a design's status, outcome and progress on a dse service."""

from __future__ import annotations

import argparse

from dse_cli.output import EXIT_OK, write_json
from dse_cli.remote import add_server_flags, client


def run(args: argparse.Namespace) -> int:
    with client(args) as dse:
        write_json(dse.status(args.design_id), args.output)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    status = commands.add_parser("status", help="a design's status, outcome and progress on a dse service")
    status.add_argument("design_id", type=int, metavar="ID")
    status.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    add_server_flags(status)
    status.set_defaults(run=run)
