"""``dse designs``: the designs of a dse service, newest first."""

from __future__ import annotations

import argparse
import sys

from dse_cli.output import EXIT_OK, write_json
from dse_cli.remote import add_server_flags, client
from dse_engine.synthesis.outcomes import Outcome
from service.status import Status


def run(args: argparse.Namespace) -> int:
    with client(args) as dse:
        page = dse.designs(status=args.status, outcome=args.outcome, limit=args.limit, offset=args.offset)
    if args.json:
        write_json(page, None)
        return EXIT_OK
    print(f"{'id':>6}  {'status':<10} {'outcome':<15} {'attempt':>7}  created")
    for item in page["items"]:
        print(
            f"{item['id']:>6}  {item['status']:<10} {item['outcome'] or '—':<15} {item['attempt']:>7}"
            f"  {item['created_at']}"
        )
    shown = len(page["items"])
    print(f"{shown} of {page['total']} design(s), from offset {page['offset']}", file=sys.stderr)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    listing = commands.add_parser("designs", help="list the designs of a dse service, newest first")
    listing.add_argument("--status", choices=[status.value for status in Status], help="only designs with this status")
    outcomes = [outcome.value for outcome in Outcome]
    listing.add_argument("--outcome", choices=outcomes, help="only designs that succeeded with this outcome")
    listing.add_argument("--limit", type=int, default=20, help="at most this many (1..100, default 20)")
    listing.add_argument("--offset", type=int, default=0, help="skip this many (default 0)")
    listing.add_argument("--json", action="store_true", help="print the page as JSON instead of a table")
    add_server_flags(listing)
    listing.set_defaults(run=run)
