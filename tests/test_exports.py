"""MATLAB (.mat) and NumPy (.npz) exports: every variable round-trips bit for bit, names are valid MATLAB."""

from __future__ import annotations

import io
import json
import re

import numpy as np
import pytest
import scipy.io

from dse_cli.main import main
from dse_cli.output import EXIT_INVALID, EXIT_OK
from dse_engine import (
    Gains,
    GainsError,
    Problem,
    error_matrix,
    gains_to_mat,
    gains_to_npz,
    verify,
)
from dse_engine.checks.verification import spectral_radius
from dse_engine.io.exports import MATLAB_NAME_LIMIT, gains_from_npz, sanitise, variable_names

MATLAB_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def same_bits(stored: np.ndarray, original: np.ndarray) -> bool:
    """Equal shape, float64, and identical bytes: no rounding anywhere on the way."""
    stored = np.asarray(stored)
    return stored.dtype == np.float64 and stored.shape == original.shape and stored.tobytes() == original.tobytes()


def awkward_problem(node_ids: tuple[str, ...] = ("sensor-1", "2.b", "node 3", "relay")) -> Problem:
    """Two states, ids that are not MATLAB names, a relay node without a sensor, a ring plus one chord."""
    C = [[[1.0, 0.0]], [[0.0, 1.0], [1.0, 1.0]], [[0.5, -0.5]], []]
    ids = node_ids
    edges = [(ids[0], ids[1]), (ids[1], ids[2]), (ids[2], ids[3]), (ids[3], ids[0]), (ids[0], ids[2])]
    return Problem.build([[1.1, 0.2], [0.0, 0.7]], C, edges, B=[[1.0], [0.0]], node_ids=ids)


def random_gains(problem: Problem, seed: int = 7) -> Gains:
    """Gains with full-precision entries (not a solution; the exports must not care)."""
    rng = np.random.default_rng(seed)
    n, N = problem.n_states, problem.n_nodes
    return Gains(
        W=rng.standard_normal((N, N)),
        L=tuple(rng.standard_normal((n, c.shape[0])) for c in problem.C),
        M=tuple(rng.standard_normal((n, n)) for _ in problem.edges),
    )


def load_mat(data: bytes) -> dict[str, np.ndarray]:
    return scipy.io.loadmat(io.BytesIO(data))


def cell_strings(cell: np.ndarray) -> list[str]:
    return [str(item[0]) if item.size else "" for item in cell.ravel()]


def test_mat_of_the_papers_gb_design_has_the_gains_and_a_stable_S(paper_designs):
    problem, result = paper_designs("gb")
    data = load_mat(gains_to_mat(problem, result.gains))
    S = error_matrix(problem, result.gains)
    assert same_bits(data["S"], S)
    assert spectral_radius(data["S"]) < 1
    assert same_bits(data["W"], result.numeric_gains(problem).W)
    for node_id, gain, c in zip(problem.node_ids, result.numeric_gains(problem).L, problem.C, strict=True):
        assert same_bits(data[f"L_{node_id}"], gain)
        assert same_bits(data[f"C_{node_id}"], c)
    for (s, t), gain in zip(problem.edges, result.numeric_gains(problem).M, strict=True):
        assert same_bits(data[f"M_{problem.node_ids[s]}_{problem.node_ids[t]}"], gain)
    assert same_bits(data["A"], problem.A) and same_bits(data["B"], problem.B)
    assert cell_strings(data["node_ids"]) == list(problem.node_ids)
    assert data["node_ids"].shape == (1, problem.n_nodes)
    edges = [tuple(cell_strings(row)) for row in data["edges"]]
    assert edges == [(problem.node_ids[s], problem.node_ids[t]) for s, t in problem.edges]


def test_mat_rebuilds_S_from_its_own_variables(paper_designs):
    """S = W⊗A + LC − M̄ from the file's W, L_i, C_i, M_ij alone: the names are enough to use the gains."""
    problem, result = paper_designs("gb")
    data = load_mat(gains_to_mat(problem, result.gains))
    names = variable_names(problem)
    gains = Gains(W=data["W"], L=tuple(data[name] for name in names.L), M=tuple(data[name] for name in names.M))
    np.testing.assert_array_equal(error_matrix(problem, gains), data["S"])


def test_npz_round_trips_every_array_bit_for_bit(paper_designs):
    problem, result = paper_designs("gb")
    with np.load(io.BytesIO(gains_to_npz(problem, result.gains)), allow_pickle=False) as archive:
        assert same_bits(archive["S"], error_matrix(problem, result.gains))
        assert same_bits(archive["W"], result.numeric_gains(problem).W)
        assert archive["node_ids"].tolist() == list(problem.node_ids)
        assert archive["edges"].shape == (len(problem.edges), 2)
    gains = gains_from_npz(gains_to_npz(problem, result.gains), problem)
    assert same_bits(gains.W, result.numeric_gains(problem).W)
    assert all(same_bits(a, b) for a, b in zip(gains.L, result.numeric_gains(problem).L, strict=True))
    assert all(same_bits(a, b) for a, b in zip(gains.M, result.numeric_gains(problem).M, strict=True))
    assert verify(problem, gains).passed


def exported_names(export, problem: Problem, gains: Gains) -> set[str]:
    data = export(problem, gains)
    if export is gains_to_mat:
        return {name for name in load_mat(data) if not name.startswith("__")}  # loadmat adds __header__ & co.
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        return set(archive.files)


@pytest.mark.parametrize(
    ("export", "parts"),
    [
        (gains_to_mat, ("sensor_1", "2_b", "node_3", "relay")),  # sanitised into MATLAB names
        (gains_to_npz, ("sensor-1", "2.b", "node 3", "relay")),  # npz keys keep the ids as they are
    ],
)
def test_awkward_ids_name_the_variables(export, parts):
    problem = awkward_problem()
    names = exported_names(export, problem, random_gains(problem))
    assert {f"{kind}_{part}" for kind in "LC" for part in parts} <= names
    a, b, c, d = parts
    assert {f"M_{a}_{b}", f"M_{b}_{c}", f"M_{c}_{d}", f"M_{d}_{a}", f"M_{a}_{c}"} <= names
    assert {"W", "S", "A", "B", "node_ids", "edges", "node_variables", "edge_variables"} <= names
    if export is gains_to_mat:
        assert all(MATLAB_NAME.match(name) and len(name) <= MATLAB_NAME_LIMIT for name in names)


def test_awkward_ids_round_trip_through_both_formats():
    problem = awkward_problem()
    gains = random_gains(problem)
    mat = load_mat(gains_to_mat(problem, gains))
    assert cell_strings(mat["node_ids"]) == list(problem.node_ids)
    assert mat["L_relay"].shape == (2, 0) and mat["C_relay"].shape == (0, 2)
    assert same_bits(mat["S"], error_matrix(problem, gains))
    assert same_bits(mat["L_2_b"], gains.L[1])
    again = gains_from_npz(gains_to_npz(problem, gains), problem)
    assert all(same_bits(a, b) for a, b in zip(again.L, gains.L, strict=True))
    assert all(same_bits(a, b) for a, b in zip(again.M, gains.M, strict=True))


def test_sanitising_replaces_every_character_outside_ascii_letters_digits_and_underscore():
    assert sanitise("a-b.c d_é/1") == "a_b_c_d___1"
    assert sanitise("12") == "12"  # valid after the L_ / C_ / M_ prefix


ACCEPTED_IDS = ("a-b", "a_b", "ü", "a_b_2")  # the first three sanitise alike or to "_", the last is taken


def mat_tables(data: dict[str, np.ndarray]) -> tuple[list[tuple[str, str]], list[str]]:
    nodes = [tuple(cell_strings(row)) for row in data["node_variables"]]
    return nodes, cell_strings(data["edge_variables"])


def test_ids_that_collide_after_sanitising_get_suffixes_in_node_order():
    problem = awkward_problem(ACCEPTED_IDS)
    names = variable_names(problem)
    assert names.L == ("L_a_b", "L_a_b_2", "L__", "L_a_b_2_2")
    assert names.C == ("C_a_b", "C_a_b_2", "C__", "C_a_b_2_2")
    assert len(set(names.M)) == len(names.M) and all(MATLAB_NAME.match(name) for name in names.M)
    assert tuple(f"L_{node_id}" for node_id in ACCEPTED_IDS) == variable_names(problem, "npz").L


def test_every_accepted_id_round_trips_through_mat_with_its_table():
    """Any ids: each gain is found by the tables node_variables / edge_variables, row for row with node_ids /
    edges, and S rebuilds from them."""
    problem = awkward_problem(ACCEPTED_IDS)
    gains = random_gains(problem)
    data = load_mat(gains_to_mat(problem, gains))
    assert all(MATLAB_NAME.match(name) for name in data if not name.startswith("__"))
    assert cell_strings(data["node_ids"]) == list(ACCEPTED_IDS)
    nodes, edges = mat_tables(data)
    assert data["node_variables"].shape == (4, 2) and data["edge_variables"].shape == (5, 1)
    for (L_name, C_name), gain, c in zip(nodes, gains.L, problem.C, strict=True):
        assert same_bits(data[L_name], gain) and same_bits(data[C_name], c)
    assert all(same_bits(data[name], gain) for name, gain in zip(edges, gains.M, strict=True))
    rebuilt = Gains(W=data["W"], L=tuple(data[L] for L, _ in nodes), M=tuple(data[name] for name in edges))
    np.testing.assert_array_equal(error_matrix(problem, rebuilt), data["S"])


def test_every_accepted_id_round_trips_through_npz_under_its_own_id():
    problem = awkward_problem(ACCEPTED_IDS)
    gains = random_gains(problem)
    data = gains_to_npz(problem, gains)
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        assert archive["node_ids"].tolist() == list(ACCEPTED_IDS)
        assert archive["node_variables"].tolist()[2] == ["L_ü", "C_ü"]
        assert same_bits(archive["L_a-b"], gains.L[0]) and same_bits(archive["L_ü"], gains.L[2])
    again = gains_from_npz(data, problem)
    assert all(same_bits(a, b) for a, b in zip((*again.L, *again.M), (*gains.L, *gains.M), strict=True))


def test_edges_whose_names_collide_get_a_suffix_in_edge_order():
    # a → b_c and a_b → c both spell M_a_b_c.
    problem = Problem.build([[0.5]], [[[1.0]]] * 4, [("a", "b_c"), ("a_b", "c")], node_ids=["a", "b_c", "a_b", "c"])
    for format in ("mat", "npz"):
        assert variable_names(problem, format).M == ("M_a_b_c", "M_a_b_c_2")
    gains = random_gains(problem)
    data = load_mat(gains_to_mat(problem, gains))
    assert same_bits(data["M_a_b_c"], gains.M[0]) and same_bits(data["M_a_b_c_2"], gains.M[1])
    assert mat_tables(data)[1] == ["M_a_b_c", "M_a_b_c_2"]


def test_npz_written_before_the_name_tables_still_reads():
    """Archives without node_variables used the sanitised names."""
    problem = awkward_problem()
    gains = random_gains(problem)
    with np.load(io.BytesIO(written := gains_to_npz(problem, gains))) as archive:
        kept = {name: archive[name] for name in archive.files if name not in ("node_variables", "edge_variables")}
    legacy = variable_names(problem, "mat")
    fresh = variable_names(problem, "npz")
    for old, new in zip((*legacy.L, *legacy.C, *legacy.M), (*fresh.L, *fresh.C, *fresh.M), strict=True):
        kept[old] = kept.pop(new)
    buffer = io.BytesIO()
    np.savez(buffer, **kept)
    assert written != buffer.getvalue()
    again = gains_from_npz(buffer.getvalue(), problem)
    assert all(same_bits(a, b) for a, b in zip((*again.L, *again.M), (*gains.L, *gains.M), strict=True))


def test_names_longer_than_matlab_allows_are_shortened_with_a_digest():
    long_a, long_b = "x" * 60 + "-a", "x" * 60 + "-b"  # the same 63 characters once prefixed
    problem = awkward_problem((long_a, long_b, "c", "d"))
    names = variable_names(problem)
    assert all(len(name) <= MATLAB_NAME_LIMIT for name in (*names.L, *names.C, *names.M))
    assert names.L[0] != names.L[1] and names.L[0].startswith("L_xxx")
    assert re.fullmatch(r"L_x{52}_[0-9a-f]{8}", names.L[0])
    assert names == variable_names(awkward_problem((long_a, long_b, "c", "d")))  # deterministic
    assert names.L[2:] == ("L_c", "L_d")
    gains = random_gains(problem)
    mat = load_mat(gains_to_mat(problem, gains))
    assert same_bits(mat[names.L[0]], gains.L[0]) and same_bits(mat[names.M[0]], gains.M[0])
    assert cell_strings(mat["node_ids"])[:2] == [long_a, long_b]
    assert same_bits(gains_from_npz(gains_to_npz(problem, gains), problem).M[0], gains.M[0])


def test_npz_of_other_nodes_or_no_archive_is_a_gains_error():
    problem = awkward_problem()
    data = gains_to_npz(problem, random_gains(problem))
    with pytest.raises(GainsError, match="differ from the problem's nodes"):
        gains_from_npz(data, awkward_problem(("p", "q", "r", "s")))
    with pytest.raises(GainsError, match=r"not an \.npz archive"):
        gains_from_npz(b"not a zip file", problem)


def test_every_array_an_npz_lacks_is_listed():
    problem = awkward_problem()
    with np.load(io.BytesIO(gains_to_npz(problem, random_gains(problem)))) as archive:
        kept = {name: archive[name] for name in archive.files}
    names = variable_names(problem, "npz")
    del kept["W"], kept[names.M[0]]
    buffer = io.BytesIO()
    np.savez(buffer, **kept)
    with pytest.raises(GainsError) as refused:
        gains_from_npz(buffer.getvalue(), problem)
    assert [error.field for error in refused.value.errors] == ["W", names.M[0]]
    assert "no such array in the archive (the weights ϖ_ij)" in str(refused.value)


def test_gains_for_another_graph_are_refused():
    problem = awkward_problem()
    gains = random_gains(problem)
    fewer = Gains(W=gains.W, L=gains.L, M=gains.M[:-1])
    with pytest.raises(GainsError, match="do not fit the problem"):
        gains_to_mat(problem, fewer)


# --- dse export ------------------------------------------------------------------------------


def test_dse_export_writes_a_mat_file_that_scipy_loads(gb_files, tmp_path, paper_designs):
    problem, result = paper_designs("gb")
    output = tmp_path / "gains.mat"
    assert main(["export", *map(str, gb_files), "--format", "mat", "--output", str(output)]) == EXIT_OK
    data = load_mat(output.read_bytes())
    assert spectral_radius(data["S"]) < 1
    assert same_bits(data["S"], error_matrix(problem, result.gains))


def test_dse_export_takes_the_format_from_the_extension(gb_files, tmp_path, paper_designs):
    problem, result = paper_designs("gb")
    output = tmp_path / "gains.npz"
    assert main(["export", *map(str, gb_files), "--output", str(output)]) == EXIT_OK
    gains = gains_from_npz(output.read_bytes(), problem)
    assert same_bits(gains.W, result.numeric_gains(problem).W)


def test_dse_export_without_a_known_format_or_gains_exits_2(gb_files, tmp_path, capsys):
    problem_path, _ = gb_files
    assert main(["export", *map(str, gb_files), "--output", str(tmp_path / "gains.txt")]) == EXIT_INVALID
    assert "must end in .mat or .npz" in capsys.readouterr().err
    failed = tmp_path / "failed.json"
    failed.write_text(json.dumps({"outcome": "not_found", "message": "none"}), encoding="utf-8")
    assert main(["export", str(problem_path), str(failed), "--output", str(tmp_path / "g.mat")]) == EXIT_INVALID
    assert "has no gains (outcome: not_found)" in capsys.readouterr().err
