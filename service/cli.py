"""The ``dse`` console script: the engine's commands plus the service's.

The engine's command line (:mod:`dse_engine.cli`) knows nothing of the service;
this module adds to its parser ``serve`` and ``db upgrade`` (run the service) and
``submit``, ``status``, ``gains`` and ``cancel`` (use one, through
:class:`service.client.DseClient`), and imports web, database and HTTP code only
when one of them runs.

Exit codes of the client commands: 0 success (for ``submit --wait``: verified
gains), 1 the design ended without gains (an outcome other than feasible, failed
or cancelled), 2 invalid input or a request the service refused (4xx), 3 the
service is unreachable, failed (5xx), or ``--timeout`` passed first.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from service.client import DseClient
    from service.config import Settings

CLIENT_COMMANDS = {"submit", "status", "gains", "cancel"}
SERVICE_COMMANDS = {"serve", "db", *CLIENT_COMMANDS}
DEFAULT_SERVER = "http://127.0.0.1:8000"
# The engine's exit codes (dse_engine.cli), repeated here so that the client commands,
# which need neither the engine nor the server, start without importing them.
EXIT_OK, EXIT_NOT_FOUND, EXIT_INVALID = 0, 1, 2
EXIT_UNAVAILABLE = 3
EXIT_INTERRUPTED = 130
GAINS_FORMATS = ("json", "npz", "mat")
# What a user can change when a design ends without gains (not_detectable's message says it already).
OUTCOME_HINTS = {
    "not_found": "raise options.max_iterations, try the other options.start, or strengthen the problem, as the"
    " trilemma says: more sensing at a node (rows of its C) or another edge; `dse analyze` names the essential"
    " nodes",
    "lmi_infeasible": "with options.lyapunov 'block_diagonal' try 'full'; otherwise strengthen a node's sensing or"
    " add an edge",
    "solver_failed": "the solver's reason is above; try the other options.start, or scale A and C to moderate"
    " magnitudes",
}


def build_parser() -> argparse.ArgumentParser:
    from dse_engine import cli as engine_cli

    return engine_cli.build_parser(extend=_add_service_commands)


def _add_service_commands(commands: argparse._SubParsersAction) -> None:
    serve = commands.add_parser("serve", help="run the HTTP API and its design workers")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    serve.set_defaults(run=cmd_serve)

    database = commands.add_parser("db", help="database maintenance")
    database_commands = database.add_subparsers(dest="db_command", required=True)
    upgrade = database_commands.add_parser("upgrade", help="apply the migrations (the server does too)")
    upgrade.set_defaults(run=cmd_db_upgrade)

    _add_client_commands(commands)


def _add_client_commands(commands: argparse._SubParsersAction) -> None:
    submit = commands.add_parser("submit", help="queue a design on a dse service; --wait shows its progress")
    submit.add_argument("problem", help="problem document (JSON)")
    submit.add_argument("--wait", action="store_true", help="wait for the outcome, one line per iteration on stderr")
    submit.add_argument(
        "--output", "-o", help="write the design (with --wait: RESULT.json, as `dse design` writes) here"
    )
    submit.add_argument("--idempotency-key", help="a retry with the same key and problem returns the same design")
    submit.add_argument("--poll", type=float, default=0.5, help="seconds between status requests (default 0.5)")
    submit.add_argument("--timeout", type=float, help="give up waiting after this many seconds (exit 3)")
    submit.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    _add_server_flags(submit)
    submit.set_defaults(run=cmd_submit)

    status = commands.add_parser("status", help="a design's status, outcome and progress on a dse service")
    status.add_argument("design_id", type=int, metavar="ID")
    status.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    _add_server_flags(status)
    status.set_defaults(run=cmd_status)

    gains = commands.add_parser("gains", help="a design's verified gains from a dse service: JSON, .npz or .mat")
    gains.add_argument("design_id", type=int, metavar="ID")
    gains.add_argument("--format", choices=GAINS_FORMATS, help="json, npz or mat (default: from --output, else json)")
    gains.add_argument("--output", "-o", help="file to write (needed for npz and mat on a terminal)")
    _add_server_flags(gains)
    gains.set_defaults(run=cmd_gains)

    cancel = commands.add_parser("cancel", help="cancel a design on a dse service")
    cancel.add_argument("design_id", type=int, metavar="ID")
    _add_server_flags(cancel)
    cancel.set_defaults(run=cmd_cancel)


def _add_server_flags(command: argparse.ArgumentParser) -> None:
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


def _settings() -> Settings:
    from pydantic import ValidationError

    from service.config import get_settings

    try:
        return get_settings()
    except ValidationError as error:
        for item in error.errors(include_url=False):
            name = "DSE_" + "_".join(str(part) for part in item["loc"]).upper()
            print(f"error: {name}: {item['msg']}", file=sys.stderr)
        raise SystemExit(EXIT_INVALID) from None


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from service.app import create_app

    # uvicorn configures only its own loggers; the service's go to stderr alike.
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     [%(name)s] %(message)s")
    uvicorn.run(create_app(_settings()), host=args.host, port=args.port, log_level="info")
    return EXIT_OK


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from service.db import migrate

    settings = _settings()
    migrate.upgrade(settings.database_url)
    print(f"database {settings.database_url} is at the latest revision", file=sys.stderr)
    return EXIT_OK


def _client(args: argparse.Namespace) -> DseClient:
    from service.client import DseClient

    return DseClient(args.server, api_key=args.api_key)


def _fail(message: str, code: int = EXIT_INVALID) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def _write_json(data: dict[str, Any], output: str | None) -> None:
    text = json.dumps(data, indent=2, ensure_ascii=False) + "\n"
    if output:
        Path(output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)


def _number(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def _print_iteration(row: dict[str, Any]) -> None:
    print(
        f"iteration {row['index']:3d}  J = {_number(row['objective'], '.6g'):>10}"
        f"  ‖QP−I‖ = {_number(row['complementarity_gap'], '.3e')}"
        f"  ρ(S) = {_number(row['spectral_radius'], '.6f')}"
        f"  λmax(SᵀQS−Q) = {_number(row['nmi_max_eigenvalue'], '+.3e')}  {row['solver_status']}",
        file=sys.stderr,
        flush=True,
    )


def _result_document(client: DseClient, design: dict[str, Any]) -> dict[str, Any]:
    """A finished design as RESULT.json: the fields `dse design` writes (so `dse simulate`, `dse plot` and
    `dse export` read it), plus the design's id, status and error."""
    history = client.history(design["id"])["iterations"]
    result: dict[str, Any] = {
        "design_id": design["id"],
        "status": design["status"],
        "outcome": design["outcome"],
        "message": design["message"],
        "error": design["error"],
        "stop_reason": design["stop_reason"],
        "iterations": design["iterations"],
        "seconds": design["seconds"],
        "objective_lower_bound": design["objective_lower_bound"],
        "history": history,
        "verification": design["verification"],
    }
    if design["outcome"] == "feasible":
        gains = client.gains(design["id"])
        result["gains"] = {key: gains[key] for key in ("node_ids", "W", "L", "M")}
    return result


def _ending(design: dict[str, Any]) -> tuple[int, str]:
    """The exit code of a finished design and the line that says how it ended."""
    status, outcome = design["status"], design["outcome"]
    if status == "succeeded" and outcome == "feasible":
        return EXIT_OK, f"feasible: {design['message']}"
    if status == "succeeded":
        hint = OUTCOME_HINTS.get(outcome)
        return EXIT_NOT_FOUND, f"{outcome}: {design['message']}" + (f"\nhint: {hint}" if hint else "")
    if status == "failed":
        return EXIT_NOT_FOUND, f"failed: {design['error']}"
    return EXIT_NOT_FOUND, f"cancelled: {design['message'] or 'the design was cancelled'}"


def cmd_submit(args: argparse.Namespace) -> int:
    document = json.loads(Path(args.problem).read_text(encoding="utf-8"))
    with _client(args) as client:
        design = client.submit(document, idempotency_key=args.idempotency_key)
        design_id = design["id"]
        print(f"design {design_id} {design['status']}: {client.base_url}/designs/{design_id}", file=sys.stderr)
        if not args.wait:
            _write_json(design, args.output)
            return EXIT_OK
        try:
            design = client.wait(
                design_id, poll=args.poll, timeout=args.timeout, on_progress=None if args.quiet else _print_iteration
            )
        except KeyboardInterrupt:
            print(
                f"interrupted: design {design_id} goes on on the server; `dse cancel {design_id}` stops it",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
        except TimeoutError:
            return _fail(
                f"design {design_id} has not finished within --timeout {args.timeout:g} s; it goes on on the"
                f" server: `dse status {design_id}` shows it, `dse cancel {design_id}` stops it",
                EXIT_UNAVAILABLE,
            )
        code, ending = _ending(design)
        print(ending, file=sys.stderr)
        _write_json(_result_document(client, design), args.output)
        return code


def cmd_status(args: argparse.Namespace) -> int:
    with _client(args) as client:
        _write_json(client.status(args.design_id), args.output)
    return EXIT_OK


def cmd_gains(args: argparse.Namespace) -> int:
    suffix = Path(args.output).suffix.lower().lstrip(".") if args.output else ""
    format = args.format or (suffix if suffix in GAINS_FORMATS else "json")
    binary = format != "json"
    if binary and not args.output and sys.stdout.isatty():
        return _fail(f"{format} is a binary file; give --output FILE, or redirect stdout")
    with _client(args) as client:
        if not binary:
            _write_json(client.gains(args.design_id), args.output)
            return EXIT_OK
        data = client.gains(args.design_id, format=format)
    if args.output:
        Path(args.output).write_bytes(data)
        print(f"wrote {args.output} ({len(data)} bytes)", file=sys.stderr)
    else:
        sys.stdout.buffer.write(data)
    return EXIT_OK


def cmd_cancel(args: argparse.Namespace) -> int:
    with _client(args) as client:
        design = client.cancel(args.design_id)
    if design["status"] == "cancelled":
        print(f"design {design['id']} cancelled", file=sys.stderr)
    else:
        print(f"design {design['id']} is {design['status']}; it stops at its next iteration", file=sys.stderr)
    _write_json(design, None)
    return EXIT_OK


def _run_client_command(run: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    try:
        import httpx
    except ImportError:
        return _fail(f"`dse {args.command}` talks HTTP through httpx, which is not installed: pip install httpx")

    from service.client import DseError

    try:
        return run(args)
    except DseError as error:
        for item in error.errors:
            print(f"error: {item.get('message') or item.get('field')}", file=sys.stderr)
        if not error.errors:
            print(f"error: {error}", file=sys.stderr)
        return EXIT_UNAVAILABLE if error.status >= 500 else EXIT_INVALID
    except httpx.TransportError as error:
        return _fail(
            f"cannot reach the dse service at {args.server}: {error} (is `dse serve` running there? --server or"
            " DSE_SERVER names another)",
            EXIT_UNAVAILABLE,
        )
    except (OSError, json.JSONDecodeError) as error:
        return _fail(str(error))


def client_parser() -> argparse.ArgumentParser:
    """Only the client commands: what ``dse submit`` and friends parse, without importing the engine."""
    parser = argparse.ArgumentParser(prog="dse")
    _add_client_commands(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: list[str] | None = None) -> int:
    arguments = sys.argv[1:] if argv is None else argv
    if arguments and arguments[0] in CLIENT_COMMANDS:
        args = client_parser().parse_args(arguments)
        return _run_client_command(args.run, args)
    args = build_parser().parse_args(arguments)
    if args.command in SERVICE_COMMANDS:
        return args.run(args)
    from dse_engine import cli as engine_cli

    # The engine's own commands keep its error handling and exit codes.
    return engine_cli.main(arguments)


if __name__ == "__main__":
    sys.exit(main())
