"""Continuous-time plants: designed on the zero-order-hold discretisation, process noise by Van Loan."""

from __future__ import annotations

import io

import numpy as np
import pytest
import scipy.io
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.signal import cont2discrete

from dse_engine import Problem, ProblemError, design, gains_to_mat, gains_to_npz, parse_problem, problem_to_document
from dse_engine.checks.verification import verify
from dse_engine.simulation.stochastic import StochasticOptions, prepare
from dse_engine.studies.changes import EdgeChange, apply_change

# ẋ = A x + B u with the eigenvalues 1 and −2: unstable, each node sees one state.
A_C = [[0.0, 1.0], [2.0, -1.0]]
B_C = [[0.0], [1.0]]
H = 0.1
Q_C = [[0.4, 0.1], [0.1, 0.2]]


def continuous_document(**system: object) -> dict:
    return {
        "system": {"A": A_C, "B": B_C, "time": "continuous", "sample_period": H, **system},
        "nodes": [{"id": "1", "C": [[1.0, 0.0]]}, {"id": "2", "C": [[0.0, 1.0]]}],
        "edges": [{"source": "1", "target": "2"}, {"source": "2", "target": "1"}],
        "options": {"noise": {"process": Q_C, "measurement": {"1": 0.1, "2": [[0.3]]}}},
    }


def test_the_problem_is_the_zero_order_hold_discretisation() -> None:
    problem = parse_problem(continuous_document())
    a_d, b_d, *_ = cont2discrete((np.array(A_C), np.array(B_C), np.eye(2), np.zeros((2, 1))), H, method="zoh")
    np.testing.assert_allclose(problem.A, expm(np.array(A_C) * H), rtol=0, atol=1e-9)
    np.testing.assert_allclose(problem.A, a_d, rtol=0, atol=1e-9)
    np.testing.assert_allclose(problem.B, b_d, rtol=0, atol=1e-9)
    assert problem.time == "continuous" and problem.sample_period == H
    np.testing.assert_array_equal(problem.sampling.A, A_C)
    np.testing.assert_array_equal(problem.sampling.B, B_C)


def test_a_plant_without_input_is_sampled_too() -> None:
    document = continuous_document()
    del document["system"]["B"]
    problem = parse_problem(document)
    assert problem.n_inputs == 0
    np.testing.assert_allclose(problem.A, expm(np.array(A_C) * H), rtol=0, atol=1e-9)
    assert "B" not in problem_to_document(problem)["system"]


def test_process_noise_is_van_loans_integral() -> None:
    """Σ_w = ∫₀ʰ e^{A s} Q_c e^{Aᵀ s} ds, integrated numerically; the measurement covariance is kept as given."""
    problem = parse_problem(continuous_document())
    a, q = np.array(A_C), np.array(Q_C)
    integral, _ = quad_vec(lambda s: expm(a * s) @ q @ expm(a.T * s), 0.0, H, epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(problem.noise.process, integral, rtol=1e-9, atol=1e-14)
    np.testing.assert_array_equal(problem.noise.process, problem.noise.process.T)
    # A discrete covariance of each sample y_i(t_k): not divided by h (kalmd's R_d = R_c/h is not used).
    np.testing.assert_array_equal(problem.noise.measurement[0], [[0.1]])
    np.testing.assert_array_equal(problem.noise.measurement[1], [[0.3]])


def test_the_design_is_of_the_sampled_plant_and_verifies_against_it() -> None:
    problem = parse_problem(continuous_document())
    result = design(problem)
    assert result.feasible, result.message
    assert f"zero-order-hold sampling of the continuous-time plant, h = {H:g}" in result.message
    discrete = Problem.build(
        problem.A, problem.C, [("1", "2"), ("2", "1")], B=problem.B, node_ids=problem.node_ids, options=problem.options
    )
    gains = result.numeric_gains(discrete)
    check = verify(discrete, gains)
    assert check.passed and check.spectral_radius < 1
    assert "zero-order-hold" not in design(discrete).message


def test_other_options_sample_the_noise_again() -> None:
    problem = parse_problem(continuous_document())
    noisier = problem.with_options(
        problem.options.model_copy(update={"noise": problem.options.noise.model_copy(update={"process": 2.0})})
    )
    a = np.array(A_C)
    integral, _ = quad_vec(lambda s: 2.0 * expm(a * s) @ expm(a.T * s), 0.0, H, epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(noisier.noise.process, integral, rtol=1e-9)
    assert noisier.sampling is problem.sampling


def test_a_simulations_noise_is_sampled_as_the_documents() -> None:
    problem = parse_problem(continuous_document())
    setup = prepare(problem, StochasticOptions.model_validate({"noise": {"process": Q_C, "measurement": 0.1}}), 10)
    np.testing.assert_allclose(setup.noise.process, problem.noise.process, rtol=1e-12)


def test_the_document_round_trips_continuous() -> None:
    problem = parse_problem(continuous_document())
    document = problem_to_document(problem)
    assert document["system"] == {"A": A_C, "B": B_C, "time": "continuous", "sample_period": H}
    assert document["options"]["noise"]["process"] == Q_C
    again = parse_problem(document)
    np.testing.assert_array_equal(again.A, problem.A)
    np.testing.assert_array_equal(again.noise.process, problem.noise.process)


def test_a_study_candidate_stays_continuous() -> None:
    problem = parse_problem(continuous_document())
    changed = apply_change(problem, EdgeChange(kind="remove_edge", source="1", target="2"))
    assert changed.sample_period == H and changed.edges == ((1, 0),)
    np.testing.assert_array_equal(changed.A, problem.A)
    np.testing.assert_array_equal(changed.noise.process, problem.noise.process)


def test_a_discrete_document_is_unchanged() -> None:
    document = continuous_document()
    document["system"] = {"A": A_C, "B": B_C}
    problem = parse_problem(document)
    spelled = parse_problem({**document, "system": {**document["system"], "time": "discrete"}})
    for same in (problem, spelled):
        np.testing.assert_array_equal(same.A, A_C)
        np.testing.assert_array_equal(same.B, B_C)
        np.testing.assert_array_equal(same.noise.process, Q_C)
        assert same.sampling is None and same.time == "discrete" and same.sample_period is None
    assert problem_to_document(problem)["system"] == {"A": A_C, "B": B_C}
    built = Problem.build(A_C, [[[1.0, 0.0]], [[0.0, 1.0]]], [("1", "2"), ("2", "1")], B=B_C)
    np.testing.assert_array_equal(built.A, problem.A)


@pytest.mark.parametrize(
    ("system", "field", "words"),
    [
        ({"sample_period": None}, "system.sample_period", "required"),
        ({"sample_period": 0}, "system.sample_period", "> 0"),
        ({"sample_period": -0.5}, "system.sample_period", "> 0"),
        ({"sample_period": float("nan")}, "system.sample_period", "> 0"),
        ({"sample_period": "0.1"}, "system.sample_period", "not the text"),
        ({"time": "discrete"}, "system.sample_period", "'discrete'"),
        ({"time": "analog"}, "system.time", "'continuous'"),
        ({"sample_period": 1e4}, "system.sample_period", "overflows"),
    ],
)
def test_errors_name_the_time_fields(system: dict, field: str, words: str) -> None:
    document = continuous_document(**system)
    if system.get("sample_period", 1) is None:
        del document["system"]["sample_period"]
    with pytest.raises(ProblemError) as raised:
        parse_problem(document)
    assert [error.field for error in raised.value.errors] == [field]
    assert words in str(raised.value)


def test_build_checks_the_time_arguments_too() -> None:
    with pytest.raises(ProblemError) as raised:
        Problem.build(A_C, [[[1.0, 0.0]]], time="continuous")
    assert [error.field for error in raised.value.errors] == ["system.sample_period"]
    with pytest.raises(ProblemError) as raised:
        Problem.build(A_C, [[[1.0, 0.0]]], sample_period=0.1)
    assert [error.field for error in raised.value.errors] == ["system.sample_period"]


@pytest.mark.parametrize("kind", ["npz", "mat"])
def test_exports_hold_the_discrete_and_the_continuous_plant(kind: str) -> None:
    problem = parse_problem(continuous_document())
    gains = design(problem).numeric_gains(problem)
    if kind == "npz":
        with np.load(io.BytesIO(gains_to_npz(problem, gains)), allow_pickle=False) as archive:
            stored = {name: archive[name] for name in archive.files}
        assert stored["sample_period"].shape == ()
    else:
        stored = scipy.io.loadmat(io.BytesIO(gains_to_mat(problem, gains)))
        assert stored["sample_period"].shape == (1, 1)
    np.testing.assert_array_equal(stored["A"], problem.A)
    np.testing.assert_array_equal(stored["B"], problem.B)
    np.testing.assert_array_equal(stored["A_continuous"], A_C)
    np.testing.assert_array_equal(stored["B_continuous"], B_C)
    assert float(np.asarray(stored["sample_period"]).ravel()[0]) == H
