"""Commands that talk to a running dse service through :class:`service.client.DseClient`:
submit, status, gains, cancel, designs, history."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dse_cli.output import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_UNAVAILABLE,
    ending,
    fail,
    print_iteration,
    write_json,
)
from dse_engine.synthesis.outcomes import Outcome
from service.status import Status

if TYPE_CHECKING:
    from service.client import DseClient

DEFAULT_SERVER = "http://127.0.0.1:8000"
GAINS_FORMATS = ("json", "npz", "mat")


def add_server_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--server",
        default=os.environ.get("DSE_SERVER") or DEFAULT_SERVER,
        help=f"the service's URL (default: $DSE_SERVER, else {DEFAULT_SERVER})",
    )
    command.add_argument(
        "--api-key",
        default=os.environ.get("DSE_API_KEY"),
        help="API key, when the service requires one (default: $DSE_API_KEY)",
    )


def client(args: argparse.Namespace) -> DseClient:
    from service.client import DseClient

    return DseClient(args.server, api_key=args.api_key)


def cmd_submit(args: argparse.Namespace) -> int:
    document = json.loads(Path(args.problem).read_text(encoding="utf-8"))
    with client(args) as dse:
        design = dse.submit(document, idempotency_key=args.idempotency_key)
        design_id = design["id"]
        print(f"design {design_id} {design['status']}: {dse.base_url}/designs/{design_id}", file=sys.stderr)
        if not args.wait:
            write_json(design, args.output)
            return EXIT_OK
        try:
            design = dse.wait(
                design_id, poll=args.poll, timeout=args.timeout, on_progress=None if args.quiet else print_iteration
            )
        except KeyboardInterrupt:
            print(
                f"interrupted: design {design_id} goes on on the server; `dse cancel {design_id}` stops it",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
        except TimeoutError:
            return fail(
                f"design {design_id} has not finished within --timeout {args.timeout:g} s; it goes on on the"
                f" server: `dse status {design_id}` shows it, `dse cancel {design_id}` stops it",
                EXIT_UNAVAILABLE,
            )
        code, closing = ending(design["status"], design["outcome"], design["message"], design["error"])
        print(closing, file=sys.stderr)
        write_json(result_document(dse, design), args.output)
        return code


def result_document(dse: DseClient, design: dict[str, Any]) -> dict[str, Any]:
    """RESULT.json of a finished design: what `dse design` writes, plus its id, status and error."""
    return {"design_id": design["id"], "status": design["status"], "error": design["error"], **dse.result(design["id"])}


def cmd_status(args: argparse.Namespace) -> int:
    with client(args) as dse:
        write_json(dse.status(args.design_id), args.output)
    return EXIT_OK


def cmd_gains(args: argparse.Namespace) -> int:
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


def cmd_cancel(args: argparse.Namespace) -> int:
    with client(args) as dse:
        design = dse.cancel(args.design_id)
    if design["status"] == Status.CANCELLED:
        print(f"design {design['id']} cancelled", file=sys.stderr)
    else:
        print(f"design {design['id']} is {design['status']}; it stops at its next iteration", file=sys.stderr)
    write_json(design, None)
    return EXIT_OK


def cmd_designs(args: argparse.Namespace) -> int:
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


def cmd_history(args: argparse.Namespace) -> int:
    with client(args) as dse:
        history = dse.history(args.design_id)
    if args.json:
        write_json(history, None)
        return EXIT_OK
    print(f"design {history['design_id']} {history['status']}, attempt {history['attempt']}", file=sys.stderr)
    for row in history["iterations"]:
        print_iteration(row)
    return EXIT_OK


def add_commands(commands: argparse._SubParsersAction) -> None:
    submit = commands.add_parser("submit", help="queue a design on a dse service; --wait shows its progress")
    submit.add_argument("problem", help="problem document (JSON)")
    submit.add_argument(
        "--wait",
        action="store_true",
        help="wait for the outcome, one line per history row (index, program, …) on stderr",
    )
    submit.add_argument(
        "--output", "-o", help="write the design (with --wait: RESULT.json, as `dse design` writes) here"
    )
    submit.add_argument("--idempotency-key", help="a retry with the same key and problem returns the same design")
    submit.add_argument("--poll", type=float, default=0.5, help="seconds between status requests (default 0.5)")
    submit.add_argument("--timeout", type=float, help="give up waiting after this many seconds (exit 3)")
    submit.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    add_server_flags(submit)
    submit.set_defaults(run=cmd_submit)

    status = commands.add_parser("status", help="a design's status, outcome and progress on a dse service")
    status.add_argument("design_id", type=int, metavar="ID")
    status.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    add_server_flags(status)
    status.set_defaults(run=cmd_status)

    gains = commands.add_parser("gains", help="a design's verified gains from a dse service: JSON, .npz or .mat")
    gains.add_argument("design_id", type=int, metavar="ID")
    gains.add_argument("--format", choices=GAINS_FORMATS, help="json, npz or mat (default: from --output, else json)")
    gains.add_argument("--output", "-o", help="file to write (needed for npz and mat on a terminal)")
    add_server_flags(gains)
    gains.set_defaults(run=cmd_gains)

    cancel = commands.add_parser("cancel", help="cancel a design on a dse service")
    cancel.add_argument("design_id", type=int, metavar="ID")
    add_server_flags(cancel)
    cancel.set_defaults(run=cmd_cancel)

    listing = commands.add_parser("designs", help="list the designs of a dse service, newest first")
    listing.add_argument("--status", choices=[status.value for status in Status], help="only designs with this status")
    outcomes = [outcome.value for outcome in Outcome]
    listing.add_argument("--outcome", choices=outcomes, help="only designs that succeeded with this outcome")
    listing.add_argument("--limit", type=int, default=20, help="at most this many (1..100, default 20)")
    listing.add_argument("--offset", type=int, default=0, help="skip this many (default 0)")
    listing.add_argument("--json", action="store_true", help="print the page as JSON instead of a table")
    add_server_flags(listing)
    listing.set_defaults(run=cmd_designs)

    history = commands.add_parser("history", help="a design's history on a dse service, one line per row")
    history.add_argument("design_id", type=int, metavar="ID")
    history.add_argument("--json", action="store_true", help="print the history as JSON")
    add_server_flags(history)
    history.set_defaults(run=cmd_history)
