"""The service's settings as ``dse serve`` and ``dse db`` read them, with errors named as the variables."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from dse_cli.output import EXIT_INVALID

if TYPE_CHECKING:
    from service.config import Settings


def settings() -> Settings:
    from pydantic import ValidationError

    from service.config import get_settings

    try:
        return get_settings()
    except ValidationError as error:
        for item in error.errors(include_url=False):
            name = "DSE_" + "_".join(str(part) for part in item["loc"]).upper()
            print(f"error: {name}: {item['msg']}", file=sys.stderr)
        raise SystemExit(EXIT_INVALID) from None
