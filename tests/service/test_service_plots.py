"""GET /designs/{id}/plots/convergence.{png,svg} and /plots/errors.{png,svg} against the real server:
valid images of the requested size, and problem+json when there is nothing to draw."""

from __future__ import annotations

import io
import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from matplotlib import image
from service_problems import ENDLESS, quick, stubborn
from service_support import Server, finished, wait_iterating, wait_status

from dse_engine import paper_document
from dse_engine.io.plots import DEFAULT_HEIGHT, DEFAULT_WIDTH, PIXEL_RANGE

PROBLEM_JSON = "application/problem+json"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_STEPS = 200


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory: Path = tmp_path_factory.mktemp("plots")
    server = Server(
        f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1, max_simulation_steps=MAX_STEPS
    )
    yield server
    server.stop()


@pytest.fixture(scope="module")
def client(server: Server) -> httpx.Client:
    return server.client


@pytest.fixture(scope="module")
def gb(client: httpx.Client) -> int:
    design = finished(client, paper_document("gb"))
    assert design["outcome"] == "feasible", design
    return design["id"]


@pytest.fixture(scope="module")
def blind(client: httpx.Client) -> int:
    """A design that ends not_detectable at once: no history, no gains."""
    document = quick()
    for node in document["nodes"]:
        node["C"] = [[0.0]]
    design = finished(client, document)
    assert design["outcome"] == "not_detectable", design
    return design["id"]


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, after checking that the data is a PNG matplotlib can decode."""
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    pixels = image.imread(io.BytesIO(data), format="png")
    assert pixels.shape[:2] == (height, width)
    assert np.ptp(pixels[..., :3]) > 0, "the image is blank"
    return width, height


def svg_size(data: bytes) -> tuple[str, str]:
    root = ET.fromstring(data)
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert root.find(".//{http://www.w3.org/2000/svg}path") is not None, "the drawing is empty"
    return root.get("width"), root.get("height")


def get_image(client: httpx.Client, path: str, media_type: str, **params: Any) -> bytes:
    response = client.get(path, params=params)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == media_type
    return response.content


def assert_problem(response: httpx.Response, status: int) -> dict[str, Any]:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    body = response.json()
    assert body["status"] == status and body["title"] and body["detail"]
    return body


def test_convergence_png_and_svg_have_the_requested_size(client: httpx.Client, gb: int) -> None:
    png = get_image(client, f"/designs/{gb}/plots/convergence.png", "image/png", width=640, height=360)
    assert png_size(png) == (640, 360)
    svg = get_image(client, f"/designs/{gb}/plots/convergence.svg", "image/svg+xml", width=640, height=360)
    assert svg_size(svg) == ("640px", "360px")


def test_error_png_and_svg_have_the_requested_size(client: httpx.Client, gb: int) -> None:
    path = f"/designs/{gb}/plots/errors"
    png = get_image(client, f"{path}.png", "image/png", steps=60, seed=0, width=800, height=450)
    assert png_size(png) == (800, 450)
    svg = get_image(client, f"{path}.svg", "image/svg+xml", steps=60, seed=0, width=800, height=450)
    assert svg_size(svg) == ("800px", "450px")


def test_without_a_size_the_engine_default_is_used(client: httpx.Client, gb: int) -> None:
    png = get_image(client, f"/designs/{gb}/plots/errors.png", "image/png")
    assert png_size(png) == (DEFAULT_WIDTH, DEFAULT_HEIGHT)


def test_the_convergence_of_a_design_without_gains_can_be_drawn(client: httpx.Client) -> None:
    design = finished(client, stubborn(3))
    assert design["outcome"] == "not_found", design
    png = get_image(client, f"/designs/{design['id']}/plots/convergence.png", "image/png", width=400, height=300)
    assert png_size(png) == (400, 300)
    assert_problem(client.get(f"/designs/{design['id']}/plots/errors.png"), 409)


def test_nothing_to_draw_is_409(client: httpx.Client, blind: int) -> None:
    body = assert_problem(client.get(f"/designs/{blind}/plots/convergence.png"), 409)
    assert "no recorded iterations" in body["detail"]
    body = assert_problem(client.get(f"/designs/{blind}/plots/errors.svg"), 409)
    assert "not_detectable" in body["detail"]


def test_a_running_design_has_a_convergence_plot_but_no_error_plot(client: httpx.Client) -> None:
    design = client.post("/designs", json=ENDLESS).json()
    try:
        wait_iterating(client, design["id"])
        png = get_image(client, f"/designs/{design['id']}/plots/convergence.png", "image/png")
        assert png_size(png) == (DEFAULT_WIDTH, DEFAULT_HEIGHT)
        body = assert_problem(client.get(f"/designs/{design['id']}/plots/errors.png"), 409)
        assert "running" in body["detail"]
    finally:
        client.post(f"/designs/{design['id']}/cancel")
    wait_status(client, design["id"], "cancelled")


@pytest.mark.parametrize(
    ("path", "params", "field"),
    [
        ("convergence.png", {"width": PIXEL_RANGE[0] - 1}, "query.width"),
        ("convergence.svg", {"height": PIXEL_RANGE[1] + 1}, "query.height"),
        ("errors.png", {"steps": MAX_STEPS + 1}, "query.steps"),
        ("errors.png", {"steps": -1}, "query.steps"),
        ("errors.svg", {"seed": -1971}, "query.seed"),  # as the body of POST /designs/{id}/simulations
        ("errors.gif", {}, "path.format"),
    ],
)
def test_invalid_requests_are_422_naming_the_field(
    client: httpx.Client, gb: int, path: str, params: dict[str, int], field: str
) -> None:
    body = assert_problem(client.get(f"/designs/{gb}/plots/{path}", params=params), 422)
    assert [error["field"] for error in body["errors"]] == [field]


def test_unknown_design_is_404(client: httpx.Client) -> None:
    assert_problem(client.get("/designs/987654/plots/convergence.png"), 404)
    assert_problem(client.get("/designs/987654/plots/errors.png"), 404)


def test_openapi_documents_the_image_media_types(client: httpx.Client) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in ("/designs/{design_id}/plots/convergence.{format}", "/designs/{design_id}/plots/errors.{format}"):
        content = paths[path]["get"]["responses"]["200"]["content"]
        assert {"image/png", "image/svg+xml"} <= set(content)
