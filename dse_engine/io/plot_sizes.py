"""What a picture of :mod:`dse_engine.io.plots` may be asked for: its formats and its size in pixels.

A module of its own, without matplotlib, so that the ``dse`` parser can offer the choices and
check the limits without loading the plotting stack; :mod:`dse_engine.io.plots` re-exports them.
"""

from __future__ import annotations

from typing import Literal, get_args

PlotFormat = Literal["png", "svg"]
FORMATS: tuple[str, ...] = get_args(PlotFormat)
DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_DPI = 800, 500, 100
PIXEL_RANGE = (64, 4096)  # each of width and height
DPI_RANGE = (10, 600)
