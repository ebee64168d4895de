"""``dse serve`` and ``dse db upgrade``: run the service itself."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from dse_cli.output import EXIT_INVALID, EXIT_OK

if TYPE_CHECKING:
    from service.config import Settings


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


def add_commands(commands: argparse._SubParsersAction) -> None:
    serve = commands.add_parser("serve", help="run the HTTP API and its design workers")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    serve.set_defaults(run=cmd_serve)

    database = commands.add_parser("db", help="database maintenance")
    database_commands = database.add_subparsers(dest="db_command", required=True)
    upgrade = database_commands.add_parser("upgrade", help="apply the migrations (the server does too)")
    upgrade.set_defaults(run=cmd_db_upgrade)
