"""The remote runner: the service's address and API key flags, and the client every remote command uses."""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING, Any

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


def result_document(dse: DseClient, design: dict[str, Any]) -> dict[str, Any]:
    """RESULT.json of a finished design: what `dse design` writes, plus its id, status and error."""
    return {"design_id": design["id"], "status": design["status"], "error": design["error"], **dse.result(design["id"])}
