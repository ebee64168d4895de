"""What the dashboard's scripts share: `dse serve` on a fresh SQLite file, a few designs and a study of the paper's
G_b to show, and a headless Chromium (Debian's package) driven by Playwright."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

from dse_engine import paper_document

DSE = Path(sys.executable).with_name("dse")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
NOISE = {"process": 0.01, "measurement": 0.1}
VIEWPORT = {"width": 1280, "height": 800}


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@contextmanager
def server(directory: Path, workers: int = 1) -> Iterator[httpx.Client]:
    """`dse serve` on a fresh SQLite file in ``directory``; a client of it, once it is ready."""
    port = _free_port()
    environment = {**os.environ, "DSE_DATABASE_URL": f"sqlite:///{directory / 'dse.db'}", "DSE_WORKERS": str(workers)}
    with (directory / "server.log").open("ab") as log:
        process = subprocess.Popen([str(DSE), "serve", "--port", str(port)], env=environment, stdout=log, stderr=log)
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60)
        try:
            wait(lambda: _ready(client), "the server to be ready")
            yield client
        finally:
            client.close()
            process.terminate()
            process.wait(timeout=60)


def _ready(client: httpx.Client) -> bool:
    try:
        return client.get("/ready").status_code == 200
    except httpx.TransportError:
        return False


def wait(condition: Any, what: str, timeout: float = 300) -> Any:
    deadline = time.monotonic() + timeout
    while not (value := condition()):
        if time.monotonic() > deadline:
            raise TimeoutError(f"gave up waiting for {what}")
        time.sleep(0.2)
    return value


def finished(client: httpx.Client, design_id: int) -> dict[str, Any]:
    def ended() -> dict[str, Any] | None:
        design = client.get(f"/designs/{design_id}").json()
        return design if design["status"] in ("succeeded", "failed", "cancelled") else None

    return wait(ended, f"design {design_id} to end")


def gb(**options: Any) -> dict[str, Any]:
    return {**paper_document("gb"), "options": options}


def seed_designs(client: httpx.Client) -> dict[str, int]:
    """The designs the pages show: G_b for the least variance (the per-node chart and floors), G_b feasible and
    G_b fastest (the comparison beside it), each run to its end. Their ids by name."""
    ids = {}
    for name, options in {
        "feasible": {},
        "fastest": {"objective": "fastest"},
        "min_variance": {"objective": "min_variance", "noise": NOISE, "loss_margin": True},
    }.items():
        ids[name] = client.post("/designs", json=gb(**options)).json()["id"]
        finished(client, ids[name])
    return ids


def seed_study(client: httpx.Client) -> int:
    """A study of every edge G_b could add, for the fastest observer, run to its end; its id."""
    study = client.post("/studies", json={"problem": gb(), "changes": ["add_edge"], "objective": "fastest"})
    study_id = study.json()["id"]
    wait(lambda: client.get(f"/studies/{study_id}").json()["status"] == "succeeded", "the study to end")
    return study_id


@contextmanager
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright  # a development dependency

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()
