"""The dashboard (/ui) in a real browser: headless Chromium (Debian's package, driven by Playwright) against the
real server (`dse serve` in a subprocess, one worker, a SQLite file). Every request the browser makes must go to
the server under test: any other is refused and fails the test.

Skipped, saying so, where no Chromium is installed (`.ci/run` installs it like Octave)."""

from __future__ import annotations

import io
import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import pytest
import scipy.io
from service_problems import ENDLESS
from service_support import Server, wait_for, wait_iterating, wait_status

from dse_engine import paper_document

playwright = pytest.importorskip("playwright.sync_api")
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",  # the tests may run as root
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
KEYS = "ui-key-a,ui-key-b"
PATIENCE_MS = 60_000
UNDER_TEST: set[str] = set()  # host:port of each server this module started


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args: dict[str, Any]) -> dict[str, Any]:
    """pytest-playwright's browser is the system's Chromium: Playwright's own download is not used."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium); the dashboard's browser tests are skipped")
    return {**browser_type_launch_args, "executable_path": CHROMIUM, "args": CHROMIUM_ARGS}


@pytest.fixture(scope="module")
def browser(launch_browser: Any, playwright: Any) -> Iterator[Any]:
    """One browser for the module. Playwright's sync API marks its event loop as running in this thread while it is
    started, so it is stopped with the module: the suite's later modules on this process may use asyncio."""
    browser = launch_browser()
    yield browser
    browser.close()
    playwright.stop()  # pytest-playwright stops it again at the end of the session, which does nothing


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory = tmp_path_factory.mktemp("ui")
    server = Server(f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1, events_poll_seconds=0.05)
    UNDER_TEST.add(urlsplit(server.base_url).netloc)
    yield server
    server.stop()


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory = tmp_path_factory.mktemp("ui-keys")
    server = Server(f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1, api_keys=KEYS)
    UNDER_TEST.add(urlsplit(server.base_url).netloc)
    yield server
    server.stop()


@pytest.fixture
def only_local(context: Any) -> Iterator[list[str]]:
    """Refuse, and record, every request of the browser to anything but a server under test (its host and port);
    the test fails at its end if there was one."""
    foreign: list[str] = []

    def guard(route: Any) -> None:
        url = route.request.url
        if urlsplit(url).netloc in UNDER_TEST:
            route.continue_()
        else:
            foreign.append(url)
            route.abort()

    context.route("**/*", guard)
    yield foreign
    assert foreign == [], f"the dashboard asked for something from another host: {foreign}"


def printed_number(text: str) -> float:
    """A number as the pages print it: 0.631272, or 1.44095·10⁻⁴."""
    mantissa, _, power = text.partition("·10")
    exponent = power.translate(str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789"))
    return float(mantissa) * 10 ** int(exponent or 0)


def blocker(server: Server) -> int:
    """Occupy the one worker with a design that runs until cancelled; its id."""
    design = server.client.post("/designs", json=ENDLESS).json()
    wait_iterating(server.client, design["id"])
    return design["id"]


def test_a_design_submitted_through_the_form_goes_live_and_its_mat_file_loads(
    server: Server, page: Any, only_local: list[str], tmp_path: Path
) -> None:
    # G_b, objective fastest: a dozen history rows in about a second. It waits behind a running design, so that the
    # page is open, and listening, before its first row is recorded: every row it then shows has arrived live.
    busy = blocker(server)
    page.goto(f"{server.base_url}/ui/submit?example=gb")
    page.get_by_label("options").fill(json.dumps({"objective": "fastest"}))
    page.get_by_role("button", name="Submit the design").click()
    page.wait_for_url("**/ui/designs/*")
    design_id = int(page.url.rsplit("/", 1)[1])
    assert server.client.get(f"/designs/{design_id}").json()["status"] == "queued"
    page.wait_for_function("document.querySelector('#outcome[sse-connect]') !== null")
    page.evaluate(
        """() => { window.arrived = 0; new MutationObserver(changes => { for (const change of changes)
            for (const node of change.addedNodes) if (node.tagName === 'TR') window.arrived += 1; })
            .observe(document.querySelector('#history'), {childList: true}); }"""
    )
    server.client.post(f"/designs/{busy}/cancel")

    verdict = page.locator("#verdict")
    verdict.wait_for(timeout=PATIENCE_MS)
    detail = wait_status(server.client, design_id, "succeeded")
    rho = detail["verification"]["spectral_radius"]
    shown = re.fullmatch(r"Feasible: verified gains, ρ\(S\) = (.+)\.", verdict.inner_text())
    assert shown and printed_number(shown[1]) == pytest.approx(rho, rel=5e-6), "ρ(S) to 6 digits, as the API has it"
    assert page.evaluate("window.arrived") >= 3, "history rows appeared live, one by one, before the verdict"
    history = server.client.get(f"/designs/{design_id}/history").json()["iterations"]
    assert page.locator("#history tr.iteration").count() == len(history)
    assert page.locator("#headline-status").inner_text() == "succeeded"

    with page.expect_download() as download:
        page.locator("#download-mat").click()
    path = tmp_path / "gains.mat"
    download.value.save_as(path)
    gains = scipy.io.loadmat(path)
    # The error matrix of the file has the spectral radius the API reports, recomputed here.
    assert np.max(np.abs(np.linalg.eigvals(gains["S"]))) == pytest.approx(rho, rel=1e-9)
    api_file = server.client.get(f"/designs/{design_id}/gains", params={"format": "mat"}).content
    assert np.array_equal(scipy.io.loadmat(io.BytesIO(api_file))["W"], gains["W"])


def test_a_malformed_document_shows_the_error_beside_the_field_it_names(
    server: Server, page: Any, only_local: list[str]
) -> None:
    page.goto(f"{server.base_url}/ui/submit")
    nodes = json.dumps([{"id": "1", "C": [[1.0]]}])
    page.get_by_label("system").fill('{"A": [[1.0, 2.0]]}')
    page.get_by_label("nodes").fill(nodes)
    page.get_by_role("button", name="Submit the design").click()

    error = page.locator("#field-system .field-error")
    assert "system.A" in error.inner_text() and "square" in error.inner_text()
    assert page.get_by_label("system").get_attribute("aria-describedby") == "error-system"
    assert page.locator("#field-nodes .field-error").count() == 0
    assert json.loads(page.get_by_label("system").input_value()) == {"A": [[1.0, 2.0]]}, "what was typed is kept"
    assert json.loads(page.get_by_label("nodes").input_value()) == json.loads(nodes)


def test_a_running_design_is_cancelled_from_its_page(server: Server, page: Any, only_local: list[str]) -> None:
    design_id = blocker(server)
    page.goto(f"{server.base_url}/ui/designs/{design_id}")
    page.get_by_role("button", name="Cancel this design").click()
    page.locator("#verdict").wait_for(timeout=PATIENCE_MS)
    assert page.locator("#verdict").inner_text() == "The design was cancelled."
    assert server.client.get(f"/designs/{design_id}").json()["status"] == "cancelled"


def test_a_study_page_shows_the_ranking_and_the_recommended_edge_on_the_graph(
    server: Server, page: Any, only_local: list[str]
) -> None:
    changes = [{"kind": "add_edge", "source": "1", "target": "3"}, {"kind": "add_edge", "source": "3", "target": "5"}]
    study = server.client.post("/studies", json={"problem": paper_document("gb"), "changes": changes}).json()
    page.goto(f"{server.base_url}/ui/studies/{study['id']}")

    def ended() -> dict[str, Any] | None:
        answer = server.client.get(f"/studies/{study['id']}").json()
        return answer if answer["status"] == "succeeded" else None

    answer = wait_for(ended, "the study to end")
    page.locator("#study .badge.succeeded").wait_for(timeout=PATIENCE_MS)  # the page follows by itself
    rows = page.locator("#ranking tbody tr")
    assert rows.count() == len(answer["results"]) == 2
    for rank, result in enumerate(answer["results"]):
        cells = rows.nth(rank).locator("td")
        assert cells.nth(1).inner_text() == f"add edge {result['change']['source']}→{result['change']['target']}"
        assert cells.nth(7).inner_text() == f"#{result['design_id']}"
    best = answer["best"]["change"]
    drawn = page.locator("svg.graph .change")
    assert drawn.count() == 1 and drawn.get_attribute("data-edge") == f"{best['source']}→{best['target']}"
    assert f"{best['source']}→{best['target']}" in page.locator("#recommended").inner_text()


def test_with_api_keys_no_key_shows_nothing_and_another_keys_design_is_not_found(
    keyed_server: Server, page: Any, only_local: list[str]
) -> None:
    theirs = keyed_server.client.post("/designs", json=paper_document("gb")).json()["id"]  # key a's
    base = keyed_server.base_url

    for path in ("/ui/designs", f"/ui/designs/{theirs}", f"/ui/designs/{theirs}/download/problem.json"):
        response = page.goto(base + path)
        assert response.status == 401
        assert page.get_by_label("API key").is_visible() and page.locator("[id^=design-]").count() == 0
        assert "Design #" not in page.content()

    page.get_by_label("API key").fill("ui-key-b")
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_url("**/ui/designs/*/download/problem.json")  # back where it was asked for: found nothing
    assert page.goto(f"{base}/ui/designs").status == 200
    assert page.locator("[id^=design-]").count() == 0, "key b sees none of key a's designs"
    assert page.goto(f"{base}/ui/designs/{theirs}").status == 404
    assert page.goto(f"{base}/ui/designs/{theirs}/download/gains.mat").status == 404
    cookie = next(cookie for cookie in page.context.cookies() if cookie["name"] == "dse_key")
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict" and cookie["path"] == "/ui"
    assert "ui-key-b" not in page.url

    page.get_by_role("button", name="Sign out").click()
    response = page.goto(f"{base}/ui/designs")
    assert response.status == 401
    page.get_by_label("API key").fill("ui-key-a")
    page.get_by_role("button", name="Sign in").click()
    page.wait_for_url("**/ui/designs")
    assert page.locator(f"#design-{theirs}").is_visible(), "its own key sees it"
