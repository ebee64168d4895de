"""What the file and picture routes share: the formats, their media types and OpenAPI entries, the size
parameters of a picture, and the gains as a ``.npz`` or ``.mat`` download."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any

from fastapi import Path, Query, Response

from dse_engine import Gains, Problem, gains_to_mat, gains_to_npz
from dse_engine.io import plots
from service.store.records import DesignRecord


class GainsFormat(StrEnum):
    JSON = "json"
    NPZ = "npz"
    MAT = "mat"


class ImageFormat(StrEnum):
    PNG = "png"
    SVG = "svg"


GAINS_MEDIA_TYPES = {GainsFormat.NPZ: "application/x-npz", GainsFormat.MAT: "application/x-matlab-data"}
IMAGE_MEDIA_TYPES = {ImageFormat.PNG: "image/png", ImageFormat.SVG: "image/svg+xml"}
_WRITERS = {GainsFormat.NPZ: gains_to_npz, GainsFormat.MAT: gains_to_mat}
_BINARY = {"schema": {"type": "string", "format": "binary"}}

GainsFormatQuery = Annotated[
    GainsFormat,
    Query(
        description="`json` (the document below); `npz` for `numpy.load`; `mat` for MATLAB's `load` and"
        " `scipy.io.loadmat`. Both files hold `W`, `L_<node>`, `M_<source>_<target>`, the error matrix `S`,"
        " `A`, `B`, `C_<node>`, `node_ids`, `edges` and the tables `node_variables` (the `L_`/`C_` names of"
        " each node) and `edge_variables` (the `M_` name of each edge). In `mat`, characters other than ASCII"
        " letters, digits and `_` in a node id become `_` in variable names, and a name already taken gets `_2`,"
        " `_3`, …; in `npz` the ids are kept as they are.",
    ),
]
GAINS_FILE_RESPONSE: dict[str, Any] = {
    "description": "The gains: JSON, or with `format=npz` / `format=mat` a file download.",
    "content": {media_type: _BINARY for media_type in GAINS_MEDIA_TYPES.values()},
}
IMAGE_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The picture, `width`×`height` pixels (PNG) or an SVG of that size.",
        "content": {"image/png": _BINARY, "image/svg+xml": {"schema": {"type": "string"}}},
    }
}

_low, _high = plots.PIXEL_RANGE
Width = Annotated[int, Query(ge=_low, le=_high, description="Width in pixels.")]
Height = Annotated[int, Query(ge=_low, le=_high, description="Height in pixels.")]
Format = Annotated[ImageFormat, Path(description="`png` or `svg`.")]


def _attachment(design_id: int, extension: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="design-{design_id}.{extension}"'}


def gains_file(design: DesignRecord, problem: Problem, gains: Gains, format: GainsFormat) -> Response:
    """The verified gains as a ``.npz`` or ``.mat`` download: every accepted node id has variable names."""
    data = _WRITERS[format](problem, gains)
    return Response(data, media_type=GAINS_MEDIA_TYPES[format], headers=_attachment(design.id, format))
