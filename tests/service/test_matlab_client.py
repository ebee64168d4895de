"""The MATLAB / GNU Octave client (clients/matlab) under Octave, against the real server.

Octave runs as ``octave-cli --eval``; what it received is written to files (JSON text, .mat)
and compared here with what the service answers over HTTP. Skipped, saying so, where
``octave-cli`` is not installed (``.ci/run`` installs it with apt when it can).
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io
from service_support import Server

from dse_engine import paper_document, parse_problem

OCTAVE = shutil.which("octave-cli")
CLIENT = Path(__file__).resolve().parents[2] / "clients" / "matlab"
JSON = {"Content-Type": "application/json"}
KEY = "matlab-0123456789"
OCTAVE_TIMEOUT = 600.0  # seconds one Octave run may take (the paper's designs run inside the slow one)

pytestmark = pytest.mark.skipif(
    OCTAVE is None, reason="octave-cli is not installed: the MATLAB/Octave client was not tested"
)

# The paper's G_b in MATLAB: the same data as dse_engine/examples/paper_gb.json.
GB_IN_MATLAB = """
A = diag([-1.5 10 -2 -3 -2]);
B = [1 0; 0 1; 0 1; 1 0; 1 0];
I = eye(5);
C = {I(1,:), I(2,:), I(3,:), I(4,:), I(5,:)};
E = [1 2; 2 3; 3 4; 2 4; 4 5; 5 1];
"""


def octave(script: str, cwd: Path, timeout: float = OCTAVE_TIMEOUT) -> str:
    """Run ``script`` in octave-cli with the client on the path; its output, or the test fails."""
    assert OCTAVE is not None
    code = f"addpath('{CLIENT}'); {script}"
    done = subprocess.run(
        [OCTAVE, "--no-gui", "--quiet", "--eval", code],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if done.returncode != 0:
        pytest.fail(f"octave-cli exited with {done.returncode}\n--- stdout\n{done.stdout}\n--- stderr\n{done.stderr}")
    return done.stdout


def write_json(name: str) -> str:
    """Octave code that writes the variable ``name`` to ``<name>.json`` (jsonencode)."""
    return f"fid = fopen('{name}.json', 'w'); fprintf(fid, '%s', jsonencode({name})); fclose(fid);"


def read_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """One real server for the module, with an API key (its helper client sends it too)."""
    where = tmp_path_factory.mktemp("matlab_server")
    server = Server(f"sqlite:///{where / 'dse.db'}", where / "server.log", workers=2, api_keys=KEY)
    yield server
    server.stop()


def test_dse_problem_writes_the_problem_document(tmp_path: Path) -> None:
    """dse_problem + DseClient.encode give exactly the paper's document; 1×1 matrices stay [[a]], a relay's
    C is [], and a document read with jsondecode is written back unchanged."""
    (tmp_path / "paper_gb.json").write_text(json.dumps(paper_document("gb")), encoding="utf-8")
    octave(
        GB_IN_MATLAB
        + """
        gb = DseClient.encode(dse_problem(A, C, E, 'B', B));
        decoded = DseClient.encode(jsondecode(fileread('paper_gb.json')));
        scalar = DseClient.encode(dse_problem(0.5, {1, []}, [1 2; 2 1]));
        named = DseClient.encode(dse_problem(0.5, {2}, [], 'B', 3, 'Nodes', {'only'}, ...
            'Options', struct('max_iterations', 7, 'noise', struct('process', 0.01, 'measurement', 0.1))));
        relay = DseClient.encode(dse_problem([0.5 1; 0 0.25], {[1 0], zeros(0, 2), [0 1; 1 1]}, ...
            [1 2; 2 3; 3 1; 2 1], 'Nodes', {'s1', 'relay', 's3'}));
        try
          dse_problem(1, {1, 1}, [1 3]);
          bad_edge = '';
        catch failure
          bad_edge = failure.message;
        end
        """
        + "".join(write_json(name) for name in ("gb", "decoded", "scalar", "named", "relay", "bad_edge")),
        tmp_path,
    )
    documents = {name: json.loads(read_json(tmp_path / f"{name}.json")) for name in ("gb", "decoded")}
    for name, document in documents.items():
        assert document == paper_document("gb"), name
        parse_problem(document)

    scalar = json.loads(read_json(tmp_path / "scalar.json"))
    assert scalar == {
        "system": {"A": [[0.5]]},
        "nodes": [{"id": "1", "C": [[1]]}, {"id": "2", "C": []}],
        "edges": [{"source": "1", "target": "2"}, {"source": "2", "target": "1"}],
    }
    problem = parse_problem(scalar)
    assert (problem.n_states, problem.n_nodes, problem.n_inputs) == (1, 2, 0)

    named = json.loads(read_json(tmp_path / "named.json"))
    assert named == {
        "system": {"A": [[0.5]], "B": [[3]]},
        "nodes": [{"id": "only", "C": [[2]]}],
        "edges": [],
        "options": {"max_iterations": 7, "noise": {"process": 0.01, "measurement": 0.1}},
    }
    assert parse_problem(named).options.max_iterations == 7

    relay = json.loads(read_json(tmp_path / "relay.json"))
    assert relay["system"] == {"A": [[0.5, 1], [0, 0.25]]}
    assert relay["nodes"] == [
        {"id": "s1", "C": [[1, 0]]},
        {"id": "relay", "C": []},
        {"id": "s3", "C": [[0, 1], [1, 1]]},
    ]
    assert relay["edges"][1] == {"source": "relay", "target": "s3"}
    assert parse_problem(relay).node_ids == ("s1", "relay", "s3")

    assert "edges(1, :)" in read_json(tmp_path / "bad_edge.json")


@pytest.mark.slow
def test_paper_gb_from_octave(server: Server, tmp_path: Path) -> None:
    """Submitted by path and as a dse_problem struct, waited for, its gains loaded from the .mat file,
    its result read and its errors simulated: each what the service answers over HTTP."""
    (tmp_path / "paper_gb.json").write_text(json.dumps(paper_document("gb")), encoding="utf-8")
    output = octave(
        GB_IN_MATLAB
        + f"""
        c = DseClient('{server.base_url}/', 'ApiKey', '{KEY}');
        by_path = c.submit('paper_gb.json');
        by_struct = c.submit(dse_problem(A, C, E, 'B', B));
        try
          c.wait(by_path, 'Timeout', 0.2, 'Interval', 0.1);
          early = struct('identifier', '', 'message', '');
        catch failure
          early = struct('identifier', failure.identifier, 'message', failure.message);
        end
        first = c.wait(by_path, 'Interval', 0.25, 'Timeout', 500);
        second = c.wait(by_struct, 'Interval', 0.25, 'Timeout', 500);
        g = c.gains(by_path);
        save('-v6', 'gains.mat', '-struct', 'g');
        r = c.result(by_path);
        s = c.simulate(by_path, 40);
        norms = s.norms;
        save('-v6', 'norms.mat', 'norms');
        lengths = cellfun(@numel, struct2cell(s.error_norms));
        summary = struct('by_path', by_path, 'by_struct', by_struct, 'first', first.status, ...
            'second', second.status, 'outcome', r.outcome, 'steps', s.steps, 'lengths', lengths(:)', ...
            'early', early, 'rho', max(abs(eig(g.S))), 'verified_rho', r.verification.spectral_radius);
        """
        + write_json("summary"),
        tmp_path,
    )
    summary = read_json(tmp_path / "summary.json")
    by_path, by_struct = summary["by_path"], summary["by_struct"]
    client = server.client

    assert summary["early"]["identifier"] == "DseClient:timeout", summary
    assert f"design {by_path} is still" in summary["early"]["message"]
    assert f"design {by_path}: succeeded, outcome feasible" in output  # wait printed the progress
    assert summary["first"] == summary["second"] == "succeeded"
    assert summary["outcome"] == "feasible"

    # The struct built by dse_problem is the paper's document, as the file was.
    stored = client.get(f"/designs/{by_struct}/problem").json()
    assert stored == client.get(f"/designs/{by_path}/problem").json()
    assert {key: stored[key] for key in ("system", "nodes", "edges")} == paper_document("gb")

    gains = client.get(f"/designs/{by_path}/gains").json()
    loaded = scipy.io.loadmat(tmp_path / "gains.mat")
    names = {"W", "S", "node_variables", "edge_variables", *(f"L_{node}" for node in gains["node_ids"])}
    names |= {f"M_{edge['source']}_{edge['target']}" for edge in gains["M"]}
    assert names <= set(loaded), sorted(set(loaded))
    np.testing.assert_array_equal(loaded["W"], np.array(gains["W"]))
    for node in gains["node_ids"]:
        np.testing.assert_array_equal(loaded[f"L_{node}"], np.array(gains["L"][node]))
    for edge in gains["M"]:
        np.testing.assert_array_equal(loaded[f"M_{edge['source']}_{edge['target']}"], np.array(edge["M"]))
    assert loaded["S"].shape == (25, 25)
    # In Octave, max(abs(eig(c.gains(id).S))) is the design's verified ρ(S).
    assert summary["rho"] == pytest.approx(summary["verified_rho"], rel=1e-9)

    simulation = client.post(f"/designs/{by_path}/simulations", json={"steps": 40}).json()
    assert summary["steps"] == 40 and summary["lengths"] == [41] * 5
    norms = scipy.io.loadmat(tmp_path / "norms.mat")["norms"]
    expected = np.array([simulation["error_norms"][node] for node in gains["node_ids"]]).T
    assert norms.shape == (41, 5)
    np.testing.assert_allclose(norms, expected, rtol=1e-12, atol=0)


def test_refusals_raise_the_problem_detail_and_fields(server: Server, tmp_path: Path) -> None:
    """A bad problem (a non-square A, an edge to no node) and an unknown design raise errors with the
    problem+json detail and every invalid field."""
    octave(
        f"""
        c = DseClient('{server.base_url}', 'ApiKey', '{KEY}');
        bad = struct('system', struct('A', [1 2 3; 4 5 6]), 'nodes', struct('id', '1', 'C', [1 0 0]), ...
                     'edges', struct('source', '1', 'target', '9'));
        fid = fopen('bad.json', 'w'); fprintf(fid, '%s', DseClient.encode(bad)); fclose(fid);
        try
          c.submit(bad);
          refused = struct('identifier', '', 'message', '');
        catch failure
          refused = struct('identifier', failure.identifier, 'message', failure.message);
        end
        last = c.LastError;
        try
          c.result(987654);
          missing = struct('identifier', '', 'message', '');
        catch failure
          missing = struct('identifier', failure.identifier, 'message', failure.message);
        end
        """
        + write_json("refused")
        + write_json("last")
        + write_json("missing"),
        tmp_path,
    )
    answer = server.client.post("/designs", content=(tmp_path / "bad.json").read_bytes(), headers=JSON)
    assert answer.status_code == 422
    body = answer.json()
    fields = [error["field"] for error in body["errors"]]
    assert {"system.A", "edges[0].target"} <= set(fields), body

    refused = read_json(tmp_path / "refused.json")
    assert refused["identifier"] == "DseClient:http422"
    assert body["detail"] in refused["message"]
    for error in body["errors"]:
        assert error["field"] in refused["message"] and error["message"] in refused["message"]
    last = read_json(tmp_path / "last.json")
    assert last["detail"] == body["detail"] and last["status"] == 422

    missing = read_json(tmp_path / "missing.json")
    detail = server.client.get("/designs/987654/result").json()["detail"]
    assert missing["identifier"] == "DseClient:http404" and detail in missing["message"]


def test_api_key_is_sent_as_a_bearer_token(server: Server, tmp_path: Path) -> None:
    octave(
        f"""
        with_key = struct('identifier', '', 'message', '', 'total', -1);
        without = with_key;
        try
          keyed = DseClient('{server.base_url}', 'ApiKey', '{KEY}');
          page = keyed.request('GET', '/designs');
          with_key.total = page.total;
        catch failure
          with_key = struct('identifier', failure.identifier, 'message', failure.message, 'total', -1);
        end
        try
          anonymous = DseClient('{server.base_url}');
          anonymous.request('GET', '/designs');
        catch failure
          without = struct('identifier', failure.identifier, 'message', failure.message, 'total', -1);
        end
        """
        + write_json("with_key")
        + write_json("without"),
        tmp_path,
    )
    with_key = read_json(tmp_path / "with_key.json")
    assert with_key["identifier"] == "" and with_key["total"] == server.client.get("/designs").json()["total"]
    without = read_json(tmp_path / "without.json")
    assert without["identifier"] == "DseClient:http401" and "Authorization: Bearer" in without["message"]
