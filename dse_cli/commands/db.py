"""``dse db upgrade``: apply the database migrations."""

from __future__ import annotations

import argparse
import sys

from dse_cli.output import EXIT_OK
from dse_cli.settings import settings


def run(args: argparse.Namespace) -> int:
    from service.db import migrate

    database_url = settings().database_url
    migrate.upgrade(database_url)
    print(f"database {database_url} is at the latest revision", file=sys.stderr)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    database = commands.add_parser("db", help="database maintenance")
    database_commands = database.add_subparsers(dest="db_command", required=True)
    upgrade = database_commands.add_parser("upgrade", help="apply the migrations (the server does too)")
    upgrade.set_defaults(run=run)
