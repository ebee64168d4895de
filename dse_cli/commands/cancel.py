"""``dse cancel``: cancel a design on a dse service."""

from __future__ import annotations

import argparse
import sys

from dse_cli.output import EXIT_OK, write_json
from dse_cli.remote import add_server_flags, client
from service.status import Status


def run(args: argparse.Namespace) -> int:
    with client(args) as dse:
        design = dse.cancel(args.design_id)
    if design["status"] == Status.CANCELLED:
        print(f"design {design['id']} cancelled", file=sys.stderr)
    else:
        print(f"design {design['id']} is {design['status']}; it stops at its next iteration", file=sys.stderr)
    write_json(design, None)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    cancel = commands.add_parser("cancel", help="cancel a design on a dse service")
    cancel.add_argument("design_id", type=int, metavar="ID")
    add_server_flags(cancel)
    cancel.set_defaults(run=run)
