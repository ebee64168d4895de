"""The ``dse`` console script: one parser, one error handler, one set of exit codes (:mod:`dse_cli.output`)."""

from __future__ import annotations

import argparse
import json
import sys

from dse_cli.commands import (
    advise,
    analyze,
    cancel,
    compare,
    db,
    design,
    designs,
    example,
    export,
    gains,
    history,
    plot,
    serve,
    simulate,
    status,
    submit,
)
from dse_cli.output import EXIT_INVALID, EXIT_UNAVAILABLE, fail
from dse_engine import DseError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dse", description="Design, verify and simulate distributed state observers, locally or on a service."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    # In the order `dse --help` lists them: the local verbs, the service itself, then the remote verbs.
    for verb in (analyze, design, simulate, compare, example, plot, export, advise, serve, db):
        verb.add_command(commands)
    for verb in (submit, status, gains, cancel, designs, history):
        verb.add_command(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except DseError as error:
        for item in error.errors:
            print(f"error: {item}", file=sys.stderr)
        return EXIT_INVALID
    except (OSError, json.JSONDecodeError) as error:
        return fail(str(error))
    except Exception as error:
        code = _remote_failure(error, args)
        if code is None:
            raise
        return code


def _remote_failure(error: Exception, args: argparse.Namespace) -> int | None:
    """The exit code of an error answer of the service or of a failure to reach it; None for other errors.

    httpx and the service's client are imported by the remote commands only (they cost a local design a
    tenth of a second), so an error can be theirs only when they are loaded.
    """
    client, httpx = sys.modules.get("service.client"), sys.modules.get("httpx")
    if client is not None and isinstance(error, client.DseError):
        for item in error.errors:
            print(f"error: {item.get('message') or item.get('field')}", file=sys.stderr)
        if not error.errors:
            print(f"error: {error}", file=sys.stderr)
        return EXIT_UNAVAILABLE if error.status >= 500 else EXIT_INVALID
    if httpx is not None and isinstance(error, httpx.TransportError):
        return fail(
            f"cannot reach the dse service at {args.server}: {error} (is `dse serve` running there? --server or"
            " DSE_SERVER names another)",
            EXIT_UNAVAILABLE,
        )
    return None


if __name__ == "__main__":
    sys.exit(main())
