"""Detectability verdicts do not depend on units.

A change of state units x → Dx (A → DAD⁻¹, C_i → C_iD⁻¹), of output units (C_i → s_iC_i), or a mode that a
node measures directly moved to 10^{±12} changes which modes each node sees by nothing; the analysis must say
the same. The paper's plants are diagonal, so their verdicts are also derived here from the structure alone
(a mode λ is seen by C iff C's columns of the states with eigenvalue λ have full rank), independently of the
engine; the cases without a diagonal form are compared with the engine's verdict in the units they are given
in, which the hand-derived findings below pin down.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dse_engine import Problem, analyze, paper_problem
from dse_engine.errors import ProblemError

EXPONENT = st.floats(min_value=-6, max_value=6, allow_nan=False)


def _modes_hidden_from(A: np.ndarray, C: np.ndarray) -> list[float]:
    """For a diagonal A: its unstable eigenvalues λ whose states' columns of C have rank below their count."""
    values = np.diag(A)
    hidden = []
    for value in sorted(set(values.tolist()), key=lambda v: -abs(v)):
        states = values == value
        if abs(value) >= 1 and np.linalg.matrix_rank(C[:, states]) < np.count_nonzero(states):
            hidden.append(value)
    return hidden


def _structural_verdict(problem: Problem) -> dict:
    """What analyze() must find for a diagonal plant, from its structure (exact for the 0/1 sensors used here)."""
    A, N = problem.A, problem.n_nodes

    def hidden(nodes):
        C = problem.stacked_C(nodes) if nodes else np.zeros((0, problem.n_states))
        return _modes_hidden_from(A, C)

    jointly = not hidden(range(N))
    return {
        "jointly_detectable": jointly,
        "undetectable_modes": hidden(range(N)),
        "node_detectable": {problem.node_ids[i]: not hidden([i]) for i in range(N)},
        "node_essential": {
            problem.node_ids[j]: jointly and bool(hidden([i for i in range(N) if i != j])) for j in range(N)
        },
    }


def _verdict(problem: Problem) -> dict:
    found = analyze(problem)
    return {
        "jointly_detectable": found.jointly_detectable,
        "undetectable_modes": [m.real for m in found.undetectable_modes],
        "node_detectable": found.node_detectable,
        "node_essential": found.node_essential,
    }


def _full_verdict(problem: Problem) -> dict:
    found = analyze(problem)
    return {
        **_verdict(problem),
        "undetectable_modes": sorted((round(m.real, 6), round(abs(m.imag), 6)) for m in found.undetectable_modes),
        "marginal": found.marginally_jointly_detectable,
        "sources": [(c.nodes, c.jointly_detectable, len(c.undetectable_modes)) for c in found.source_components],
        "findings": len(found.findings),
    }


def _same_modes(found: list[float], expected: list[float]) -> bool:
    return len(found) == len(expected) and all(
        abs(f - e) <= 1e-6 * abs(e) for f, e in zip(sorted(found), sorted(expected), strict=True)
    )


def _rescaled(problem: Problem, A: np.ndarray, states: list[float], outputs: list[float]) -> Problem:
    """The problem with plant A in state units 10^states and node i's outputs in units 10^outputs[i]."""
    D = 10.0 ** np.asarray(states)
    C = [10.0**s * c / D[None, :] for s, c in zip(outputs, problem.C, strict=True)]
    edges = [(problem.node_ids[s], problem.node_ids[t]) for s, t in problem.edges]
    return Problem.build(D[:, None] * A / D[None, :], C, edges, node_ids=problem.node_ids)


def _scalings(n_states: int, n_nodes: int):
    return st.tuples(
        st.lists(EXPONENT, min_size=n_states, max_size=n_states),
        st.lists(EXPONENT, min_size=n_nodes, max_size=n_nodes),
    )


def _hidden_speed_mode() -> Problem:
    """G_b with node 2 measuring x_1 instead of x_2: nobody sees λ = 10."""
    gb = paper_problem("gb")
    C = list(gb.C)
    C[1] = np.array([[1.0, 0, 0, 0, 0]])
    return Problem.build(gb.A, C, [(gb.node_ids[s], gb.node_ids[t]) for s, t in gb.edges], node_ids=gb.node_ids)


DIAGONAL = {
    "ga": lambda: paper_problem("ga"),
    "gb": lambda: paper_problem("gb"),
    "c4prime": lambda: paper_problem("ga_c4prime"),
    "hidden": _hidden_speed_mode,
}


@pytest.mark.parametrize("case", sorted(DIAGONAL))
@settings(max_examples=40, deadline=None)
@given(data=st.data(), exponent=st.sampled_from([-12, 12]), sign=st.sampled_from([-1.0, 1.0]))
def test_verdict_of_a_diagonal_plant_is_independent_of_units_and_of_a_measured_mode_moved_far(
    case, data, exponent, sign
):
    problem = DIAGONAL[case]()
    n, N = problem.n_states, problem.n_nodes
    states, outputs = data.draw(_scalings(n, N))
    measured = [int(np.flatnonzero(c[0])[0]) for c in problem.C if c.shape[0] and np.count_nonzero(c[0]) == 1]
    moved = data.draw(st.sampled_from(measured))
    A = problem.A.copy()
    A[moved, moved] = sign * 10.0**exponent
    scaled = _rescaled(problem, A, states, outputs)
    expected = _structural_verdict(_rescaled(problem, A, [0] * n, [0] * N))
    found = _verdict(scaled)
    assert _same_modes(found.pop("undetectable_modes"), expected.pop("undetectable_modes"))
    assert found == expected


def test_a_huge_measured_mode_of_the_paper_plant_leaves_it_jointly_detectable():
    gb = paper_problem("gb")
    for value in (1e9, 1e12, 1e100):
        A = gb.A.copy()
        A[0, 0] = value
        found = analyze(_rescaled(gb, A, [0] * 5, [0] * 5))
        assert found.jointly_detectable and found.marginally_jointly_detectable, value
        assert not any(found.node_detectable.values())


def _coupled_with_hidden_modes() -> Problem:
    """x = (rotation pair, Jordan pair, stable, fast): nobody sees 1 ± j nor the defective λ = 2.

    The pair (x1, x2) with λ = 1 ± j is driven by x6 but drives nothing, and x5 drives x4; node a measures
    x3 + x4, which the Jordan block's eigenvector (1, −1) hides from; node b measures x6 (λ = 4), node c the
    stable x5.
    """
    A = np.zeros((6, 6))
    A[:2, :2] = [[1.0, -1.0], [1.0, 1.0]]
    A[2:4, 2:4] = [[3.0, 1.0], [-1.0, 1.0]]
    A[4, 4] = 0.5
    A[5, 5] = 4.0
    A[0, 5] = 0.7
    A[3, 4] = 0.2
    C = [np.array([[0, 0, 1.0, 1.0, 0, 0]]), np.array([[0, 0, 0, 0, 0, 1.0]]), np.array([[0, 0, 0, 0, 1.0, 0]])]
    return Problem.build(A, C, [("a", "b"), ("b", "c"), ("c", "a")], node_ids=["a", "b", "c"])


def test_coupled_case_hides_the_rotation_and_the_jordan_block():
    found = analyze(_coupled_with_hidden_modes())
    assert not found.jointly_detectable
    assert sorted((round(m.real, 9), round(abs(m.imag), 9)) for m in found.undetectable_modes) == [
        (1.0, 1.0),
        (1.0, 1.0),
        (2.0, 0.0),
    ]


@settings(max_examples=60, deadline=None)
@given(scalings=_scalings(6, 3), exponent=st.sampled_from([-12, 12]))
def test_hidden_modes_of_a_coupled_plant_are_reported_in_any_units(scalings, exponent):
    problem = _coupled_with_hidden_modes()
    A = problem.A.copy()
    A[5, 5] = 10.0**exponent  # node b's mode, measured directly
    expected = _full_verdict(_rescaled(problem, A, [0] * 6, [0] * 3))
    assert _full_verdict(_rescaled(problem, A, *scalings)) == expected
    assert not expected["jointly_detectable"] and len(expected["undetectable_modes"]) == 3


@pytest.mark.parametrize("value", [1e308, -1e200, 1e160])
def test_a_plant_whose_products_overflow_is_refused_naming_system_A(value):
    gb = paper_problem("gb")
    A = gb.A.copy()
    A[0, 0] = value
    with pytest.raises(ProblemError) as refused:
        _rescaled(gb, A, [0] * 5, [0] * 5)
    assert [e.field for e in refused.value.errors] == ["system.A"]
    assert "overflow" in str(refused.value)
