"""``dse submit``: queue a design on a dse service; ``--wait`` follows it."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dse_cli.output import EXIT_INTERRUPTED, EXIT_OK, EXIT_UNAVAILABLE, ending, fail, print_iteration, write_json
from dse_cli.remote import add_server_flags, client, result_document
from service.status import Status


def run(args: argparse.Namespace) -> int:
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
        # a failed or cancelled design has no RESULT.json (409), and the hints of its ending need no history
        result = result_document(dse, design) if design["status"] == Status.SUCCEEDED else None
        programs = [row.get("program", "ccl") for row in (result or {}).get("history") or []]
        options = document.get("options") if isinstance(document, dict) else None
        code, closing = ending(
            design["status"], design["outcome"], design["message"], design["error"], options, programs
        )
        print(closing, file=sys.stderr)
        write_json(result if result is not None else result_document(dse, design), args.output)
        return code


def add_command(commands: argparse._SubParsersAction) -> None:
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
    submit.set_defaults(run=run)
