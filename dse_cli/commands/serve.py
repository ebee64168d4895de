"""``dse serve``: the HTTP API and its design workers."""

from __future__ import annotations

import argparse

from dse_cli.output import EXIT_OK
from dse_cli.settings import settings


def run(args: argparse.Namespace) -> int:
    import logging

    import uvicorn

    from service.app import create_app

    # uvicorn configures only its own loggers; the service's go to stderr alike.
    logging.basicConfig(level=logging.INFO, format="%(levelname)s:     [%(name)s] %(message)s")
    uvicorn.run(create_app(settings()), host=args.host, port=args.port, log_level="info")
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    serve = commands.add_parser("serve", help="run the HTTP API and its design workers")
    serve.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    serve.set_defaults(run=run)
