"""The ``dse`` console script: the engine's commands plus ``serve`` and ``db upgrade``.

The engine's command line (:mod:`dse_engine.cli`) knows nothing of the service;
this module adds the service's commands to its parser and imports web and
database code only when one of them runs.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from dse_engine import cli as engine_cli

if TYPE_CHECKING:
    from service.config import Settings

SERVICE_COMMANDS = {"serve", "db"}


def _subcommands(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    # argparse offers no public way to reach the subparsers of a built parser.
    return next(action for action in parser._actions if isinstance(action, argparse._SubParsersAction))


def build_parser() -> argparse.ArgumentParser:
    parser = engine_cli.build_parser()
    commands = _subcommands(parser)

    serve = commands.add_parser("serve", help="run the HTTP API and its design workers")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    serve.set_defaults(run=cmd_serve)

    database = commands.add_parser("db", help="database maintenance")
    database_commands = database.add_subparsers(dest="db_command", required=True)
    upgrade = database_commands.add_parser("upgrade", help="apply the migrations (the server does too)")
    upgrade.set_defaults(run=cmd_db_upgrade)
    return parser


def _settings() -> Settings:
    from pydantic import ValidationError

    from service.config import get_settings

    try:
        return get_settings()
    except ValidationError as error:
        for item in error.errors(include_url=False):
            name = "DSE_" + "_".join(str(part) for part in item["loc"]).upper()
            print(f"error: {name}: {item['msg']}", file=sys.stderr)
        raise SystemExit(engine_cli.EXIT_INVALID) from None


def cmd_serve(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from service.app import create_app

    # uvicorn configures only its own loggers; the service's go to stderr alike.
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     [%(name)s] %(message)s")
    uvicorn.run(create_app(_settings()), host=args.host, port=args.port, log_level="info")
    return engine_cli.EXIT_OK


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from service.db import migrate

    settings = _settings()
    migrate.upgrade(settings.database_url)
    print(f"database {settings.database_url} is at the latest revision", file=sys.stderr)
    return engine_cli.EXIT_OK


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command in SERVICE_COMMANDS:
        return args.run(args)
    # The engine's own commands keep its error handling and exit codes.
    return engine_cli.main(argv)


if __name__ == "__main__":
    sys.exit(main())
