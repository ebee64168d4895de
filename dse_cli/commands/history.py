"""``dse history``: a design's history on a dse service, one line per row."""

from __future__ import annotations

import argparse
import sys

from dse_cli.output import EXIT_OK, print_iteration, write_json
from dse_cli.remote import add_server_flags, client


def run(args: argparse.Namespace) -> int:
    with client(args) as dse:
        history = dse.history(args.design_id)
    if args.json:
        write_json(history, None)
        return EXIT_OK
    print(f"design {history['design_id']} {history['status']}, attempt {history['attempt']}", file=sys.stderr)
    for row in history["iterations"]:
        print_iteration(row)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    history = commands.add_parser("history", help="a design's history on a dse service, one line per row")
    history.add_argument("design_id", type=int, metavar="ID")
    history.add_argument("--json", action="store_true", help="print the history as JSON")
    add_server_flags(history)
    history.set_defaults(run=run)
