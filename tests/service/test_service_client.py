"""service.client.DseClient and the `dse submit/status/gains/cancel` commands against the real
server (`dse serve` in a subprocess on a free loopback port, a temporary SQLite file)."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import scipy.io
from service_problems import ENDLESS, quick, stubborn
from service_support import PATIENCE, Server, free_port, wait_iterating

from dse_engine import paper_document
from service.client import DseClient, DseError

DSE = str(Path(sys.executable).with_name("dse"))
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    directory: Path = tmp_path_factory.mktemp("client")
    server = Server(f"sqlite:///{directory / 'dse.db'}", directory / "server.log", workers=1)
    yield server
    server.stop()


@pytest.fixture
def dse(server: Server) -> Iterator[DseClient]:
    with DseClient(server.base_url, timeout=30) as client:
        yield client


@pytest.fixture
def running(dse: DseClient) -> Iterator[int]:
    """A design that keeps the worker busy until the test ends; cancelled afterwards."""
    design_id = dse.submit(ENDLESS)["id"]
    wait_iterating(dse._http, design_id)
    yield design_id
    dse.cancel(design_id)
    assert dse.wait(design_id, poll=0.05, timeout=PATIENCE)["status"] == "cancelled"


def run_dse(*args: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([DSE, *args], capture_output=True, text=True, env={**os.environ, **env}, timeout=PATIENCE)


def test_the_paper_example_through_the_client(dse: DseClient) -> None:
    document = paper_document("gb")
    analysis = dse.analyze(document)
    assert analysis["jointly_detectable"] and analysis["strongly_connected"]

    submitted = dse.submit(document, idempotency_key="gb-client")
    assert submitted["status"] in {"queued", "running"}
    assert dse.submit(document, idempotency_key="gb-client")["id"] == submitted["id"]

    rows: list[dict[str, Any]] = []
    done = dse.wait(submitted["id"], poll=0.05, timeout=PATIENCE, on_progress=rows.append)
    assert done["status"] == "succeeded" and done["outcome"] == "feasible", done
    assert rows == dse.history(submitted["id"])["iterations"]
    assert dse.status(submitted["id"]) == done

    gains = dse.gains(submitted["id"])
    assert gains["node_ids"] == ["1", "2", "3", "4", "5"]
    assert gains["verification"]["passed"] and gains["verification"]["spectral_radius"] < 1
    mat = scipy.io.loadmat(io.BytesIO(dse.gains(submitted["id"], format="mat")))
    np.testing.assert_array_equal(mat["W"], gains["W"])

    simulation = dse.simulate(submitted["id"], 60, seed=0, x0=np.ones(5))
    norms = np.array(list(simulation["error_norms"].values()))
    assert norms.shape == (5, 61)
    assert norms[:, -1].max() < 1e-6 * norms[:, 0].max()

    assert dse.error_plot(submitted["id"], steps=60, width=320, height=200).startswith(PNG_SIGNATURE)
    assert dse.convergence_plot(submitted["id"], format="svg").lstrip().startswith(b"<?xml")
    assert dse.designs(status="succeeded")["items"][0]["id"] == submitted["id"]


def test_wait_reports_every_iteration_once_in_order(dse: DseClient) -> None:
    rows: list[dict[str, Any]] = []
    design_id = dse.submit(stubborn(4))["id"]
    # A slow poll, so that most iterations are recorded between two polls.
    done = dse.wait(design_id, poll=1.0, timeout=PATIENCE, on_progress=rows.append)
    assert done["outcome"] == "not_found", done
    assert [row["index"] for row in rows] == [0, 1, 2, 3, 4]
    assert rows == dse.history(design_id)["iterations"]


def test_error_responses_raise_dse_error_with_the_problem_fields(dse: DseClient) -> None:
    with pytest.raises(DseError) as missing:
        dse.status(987654)
    assert missing.value.status == 404 and missing.value.title == "Not Found"
    assert "987654" in missing.value.detail and missing.value.errors == []

    invalid = quick()
    invalid["nodes"][1]["id"] = "1"
    invalid["edges"][0]["target"] = "9"
    with pytest.raises(DseError) as refused:
        dse.submit(invalid)
    assert refused.value.status == 422
    assert {error["field"] for error in refused.value.errors} >= {"nodes[1].id", "edges[0].target"}
    assert str(refused.value).startswith("422 ")


def test_a_running_design_has_no_gains_yet_and_wait_can_time_out(dse: DseClient, running: int) -> None:
    with pytest.raises(DseError) as conflict:
        dse.gains(running, format="npz")
    assert conflict.value.status == 409 and "running" in conflict.value.detail
    with pytest.raises(TimeoutError, match=f"design {running}"):
        dse.wait(running, poll=0.05, timeout=0.2)


def test_cancel_stops_a_design(dse: DseClient) -> None:
    design_id = dse.submit(ENDLESS)["id"]
    wait_iterating(dse._http, design_id)
    assert dse.cancel(design_id)["status"] in {"running", "cancelled"}
    assert dse.wait(design_id, poll=0.05, timeout=PATIENCE)["status"] == "cancelled"


def test_the_client_closes_its_connections_when_used_as_a_context_manager(server: Server) -> None:
    with DseClient(server.base_url + "/") as client:
        assert client.designs(limit=1)["limit"] == 1
    assert client._http.is_closed


class KeyedServer(Server):
    """A server with API keys: /ready needs one too, so readiness is probed with the first."""

    def __init__(self, database_url: str, log: Path, keys: list[str]):
        self._probe = {"Authorization": f"Bearer {keys[0]}"}
        super().__init__(database_url, log, workers=1, api_keys=",".join(keys))

    def _ready(self) -> bool:
        if self.process.poll() is not None:
            pytest.fail(f"the server exited with code {self.process.returncode}")
        try:
            return self.client.get("/ready", headers=self._probe).status_code == 200
        except httpx.TransportError:
            return False


@pytest.fixture
def keyed_server(tmp_path: Path) -> Iterator[Server]:
    server = KeyedServer(f"sqlite:///{tmp_path / 'keyed.db'}", tmp_path / "server.log", ["key-one", "key-two"])
    yield server
    server.stop()


def test_the_api_key_is_sent_as_a_bearer_token(keyed_server: Server) -> None:
    with (
        DseClient(keyed_server.base_url, api_key="key-one") as one,
        DseClient(keyed_server.base_url, api_key="key-two") as two,
    ):
        design_id = one.submit(quick())["id"]
        assert one.status(design_id)["id"] == design_id
        with pytest.raises(DseError) as hidden:
            two.status(design_id)
        assert hidden.value.status == 404
    with DseClient(keyed_server.base_url) as anonymous, pytest.raises(DseError) as refused:
        anonymous.status(design_id)
    assert refused.value.status == 401 and "API key" in refused.value.detail


def test_dse_submit_waits_with_progress_and_writes_a_result_the_engine_reads(server: Server, tmp_path: Path) -> None:
    problem = tmp_path / "paper_gb.json"
    problem.write_text(json.dumps(paper_document("gb")))
    result = tmp_path / "result.json"

    submitted = run_dse(
        "submit", str(problem), "--wait", "--poll", "0.05", "--output", str(result), DSE_SERVER=server.base_url
    )
    assert submitted.returncode == 0, submitted.stderr
    assert "index   0" in submitted.stderr and "ρ(S) = 0.66" in submitted.stderr
    assert "feasible:" in submitted.stderr
    document = json.loads(result.read_text())
    assert document["outcome"] == "feasible" and document["verification"]["passed"]

    # The same keys as `dse design` writes for the same problem, and the same design.
    local = tmp_path / "local.json"
    designed = run_dse("design", str(problem), "--quiet", "--output", str(local))
    assert designed.returncode == 0, designed.stderr
    mine = json.loads(local.read_text())
    assert set(document) == set(mine) | {"design_id", "status", "error"}
    assert {document[key] for key in ("outcome", "start")} == {mine[key] for key in ("outcome", "start")}
    assert [row["program"] for row in document["history"]] == [row["program"] for row in mine["history"]]
    assert document["gains"]["node_ids"] == mine["gains"]["node_ids"]

    # The RESULT.json is the one `dse design` writes: the engine's commands take it as it is.
    mat = tmp_path / "gains.mat"
    exported = run_dse("export", str(problem), str(result), "--output", str(mat))
    assert exported.returncode == 0, exported.stderr
    served = run_dse(
        "gains", str(document["design_id"]), "--server", server.base_url, "--output", str(tmp_path / "served.mat")
    )
    assert served.returncode == 0, served.stderr
    ours, theirs = scipy.io.loadmat(mat), scipy.io.loadmat(tmp_path / "served.mat")
    np.testing.assert_array_equal(ours["S"], theirs["S"])
    assert np.max(np.abs(np.linalg.eigvals(theirs["S"]))) < 1


def test_dse_submit_exits_1_with_the_reason_when_no_gains_are_found(server: Server, tmp_path: Path) -> None:
    problem = tmp_path / "stubborn.json"
    problem.write_text(json.dumps(stubborn(3)))
    submitted = run_dse("submit", str(problem), "--wait", "--poll", "0.05", "--server", server.base_url)
    assert submitted.returncode == 1, submitted.stderr
    lines = submitted.stderr.splitlines()
    assert [line.split()[1] for line in lines if line.startswith("index")] == ["0", "1", "2", "3"]
    assert any(line.startswith("not_found: No verified gains") for line in lines)
    assert any(line.startswith("hint:") and "edge" in line for line in lines)
    assert json.loads(submitted.stdout)["outcome"] == "not_found"


def test_dse_submit_hints_what_to_change_for_an_undetectable_network(server: Server, tmp_path: Path) -> None:
    blind = paper_document("gb")
    blind["nodes"][1]["C"] = [[0, 0, 0, 0, 0]]  # node 2 alone measured the unstable mode λ = 10
    problem = tmp_path / "blind.json"
    problem.write_text(json.dumps(blind))
    submitted = run_dse("submit", str(problem), "--wait", "--poll", "0.05", "--server", server.base_url)
    assert submitted.returncode == 1, submitted.stderr
    lines = submitted.stderr.splitlines()
    assert any(line.startswith("not_detectable:") for line in lines)
    assert any(line.startswith("hint:") and "add a sensor" in line for line in lines)


def test_dse_designs_history_and_plot_from_the_service(server: Server, tmp_path: Path) -> None:
    with DseClient(server.base_url) as client:
        design_id = client.submit(quick(1.3))["id"]
        assert client.wait(design_id, poll=0.05, timeout=PATIENCE)["outcome"] == "feasible"
    listed = run_dse("designs", "--outcome", "feasible", "--json", "--server", server.base_url)
    assert listed.returncode == 0, listed.stderr
    page = json.loads(listed.stdout)
    assert design_id in [item["id"] for item in page["items"]]
    assert {item["outcome"] for item in page["items"]} == {"feasible"}
    table = run_dse("designs", "--server", server.base_url)
    assert table.returncode == 0 and f"{design_id:>6}  succeeded  feasible" in table.stdout
    history = run_dse("history", str(design_id), "--server", server.base_url)
    assert history.returncode == 0 and "block_diagonal" in history.stderr and "index   0" in history.stderr
    image = tmp_path / "convergence.png"
    plotted = run_dse("plot", "convergence", "--design", str(design_id), "-o", str(image), "--server", server.base_url)
    assert plotted.returncode == 0, plotted.stderr
    assert image.read_bytes().startswith(PNG_SIGNATURE)
    errors = tmp_path / "errors.svg"
    plotted = run_dse("plot", "errors", "--design", str(design_id), "-o", str(errors), "--server", server.base_url)
    assert plotted.returncode == 0, plotted.stderr
    assert b"<svg" in errors.read_bytes()
    both = run_dse("plot", "errors", "p.json", "r.json", "--design", "1", "-o", str(errors))
    assert both.returncode == 2 and "not both" in both.stderr


def test_dse_status_gains_and_cancel(server: Server, tmp_path: Path) -> None:
    problem = tmp_path / "endless.json"
    problem.write_text(json.dumps(ENDLESS))
    submitted = run_dse("submit", str(problem), DSE_SERVER=server.base_url)
    assert submitted.returncode == 0, submitted.stderr
    design_id = str(json.loads(submitted.stdout)["id"])

    status = run_dse("status", design_id, DSE_SERVER=server.base_url)
    assert status.returncode == 0 and json.loads(status.stdout)["id"] == int(design_id)
    gains = run_dse(
        "gains", design_id, "--format", "mat", "--output", str(tmp_path / "x.mat"), DSE_SERVER=server.base_url
    )
    assert gains.returncode == 2 and "409 Conflict" in gains.stderr
    assert not (tmp_path / "x.mat").exists()
    cancelled = run_dse("cancel", design_id, DSE_SERVER=server.base_url)
    assert cancelled.returncode == 0, cancelled.stderr
    with DseClient(server.base_url) as client:
        assert client.wait(int(design_id), poll=0.05, timeout=PATIENCE)["status"] == "cancelled"


def test_dse_client_commands_name_what_went_wrong(server: Server) -> None:
    missing = run_dse("status", "987654", "--server", server.base_url)
    assert missing.returncode == 2 and "Design 987654 does not exist" in missing.stderr
    unreachable = run_dse("status", "1", "--server", f"http://127.0.0.1:{free_port()}")
    assert unreachable.returncode == 3 and "cannot reach the dse service" in unreachable.stderr


def test_dse_advise_on_the_service_waits_and_ranks_the_candidates(server: Server, tmp_path: Path) -> None:
    blind = paper_document("gb")
    blind["nodes"][1]["C"] = [[0, 0, 0, 0, 0]]
    problem = tmp_path / "blind.json"
    problem.write_text(json.dumps(blind))
    changes = json.dumps(
        [
            {"kind": "add_sensor", "node": "4", "row": [0, 1, 0, 0, 0]},
            {"kind": "add_edge", "source": "1", "target": "3"},
        ]
    )
    output = tmp_path / "study.json"
    advised = run_dse(
        "advise",
        str(problem),
        "--changes",
        changes,
        "--server",
        server.base_url,
        "--wait",
        "--poll",
        "0.2",
        "-o",
        str(output),
    )
    assert advised.returncode == 0, advised.stderr
    study = json.loads(output.read_text())
    assert study["status"] == "succeeded" and study["best"]["change"]["node"] == "4"
    design = study["best"]["design_id"]
    with DseClient(server.base_url) as client:
        assert client.gains(design)["verification"]["passed"]  # each candidate is an ordinary design
    assert "[2/2]" in advised.stderr
    assert "adding a sensor of x_2 at node 4: feasible, ρ(S) = " in advised.stderr  # the words of `dse advise`
    assert "adding edge 1→3: not_detectable" in advised.stderr
