"""Studies: candidate changes, their validation, screening, floors, ranking and the paper's story.

The paper's example (section "Simulation Examples") has every eigenvalue of A outside
the unit circle and one sensor per state, so removing a sensor, or an edge of the
ring, leaves some mode unseen by a source component: the analysis alone decides those
candidates. Only removing 2→4 from G_b (which gives G_a) needs a design, and with noise
it costs the information floor a factor 100: the λ = 10 mode, seen by node 2 only, then
reaches node 1 in four hops instead of three, one more step of |λ|² = 100.
"""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest
import scipy.linalg
from test_design import assert_errors_vanish, assert_honest, assert_lemma_1

import dse_engine.studies.study as study_module
from dse_engine import DesignOptions, Problem, ProblemError, paper_problem, verify
from dse_engine.io.plots import ranking_plot
from dse_engine.model.gains import Gains
from dse_engine.studies.changes import EdgeChange, SensorChange, apply_change, candidate_changes
from dse_engine.studies.study import CandidateResult, Figures, Floors, Progress, floors, rank, study, summarise
from dse_engine.studies.wording import describe, label, progress_line
from dse_engine.synthesis.result import Outcome, StopReason

EDGE_24 = EdgeChange(kind="add_edge", source="2", target="4")
NOT_24 = EdgeChange(kind="remove_edge", source="2", target="4")
NOISE = {"process": 0.01, "measurement": 0.1}
C4_PRIME = SensorChange(kind="add_sensor", node="4", row=[0, 1, 0, 0, 0])  # node 4 also measures x_2


def verified(problem: Problem, change, result: CandidateResult) -> bool:
    """Re-verify a candidate's gains from its RESULT.json against its own problem."""
    candidate = apply_change(problem, change)
    gains = Gains.from_document(result.result["gains"], candidate)
    return verify(candidate, gains).passed


# --- changes -------------------------------------------------------------------------


def test_kind_names_expand_to_every_candidate_of_the_paper_ring():
    problem = paper_problem("ga")
    added = candidate_changes(problem, ["add_edge"])
    assert len(added) == 5 * 4 - 5  # ordered pairs without the ring's own edges
    assert EDGE_24 in added
    assert EdgeChange(kind="add_edge", source="1", target="2") not in added
    sensors = candidate_changes(problem, ["add_sensor"])
    assert len(sensors) == 5 * 5 - 5  # node i already measures x_i
    assert C4_PRIME in sensors
    assert len(candidate_changes(problem, ["remove_edge", "remove_sensor"])) == 10


def test_change_json_is_exactly_the_documented_shape():
    assert json.loads(EDGE_24.model_dump_json()) == {"kind": "add_edge", "source": "2", "target": "4"}
    assert C4_PRIME.model_dump() == {"kind": "add_sensor", "node": "4", "row": [0, 1, 0, 0, 0]}
    parsed = candidate_changes(paper_problem("ga"), [{"kind": "add_sensor", "node": "4", "row": [0, 1, 0, 0, 0]}])
    assert parsed == [C4_PRIME]


def test_kinds_may_be_spelled_with_hyphens_as_the_command_line_takes_them():
    problem = paper_problem("ga")
    assert candidate_changes(problem, ["add-edge"]) == candidate_changes(problem, ["add_edge"])
    explicit = candidate_changes(problem, [{"kind": "add-sensor", "node": "4", "row": [0, 1, 0, 0, 0]}])
    assert explicit == [C4_PRIME] and explicit[0].kind == "add_sensor"
    removal = candidate_changes(paper_problem("gb"), [{"kind": "remove-edge", "source": "2", "target": "4"}])
    assert removal == [EdgeChange(kind="remove_edge", source="2", target="4")]
    with pytest.raises(ProblemError) as caught:
        candidate_changes(problem, ["add-link"])
    assert caught.value.errors[0].field == "changes[0]" and "'add-link'" in caught.value.errors[0].message


def test_invalid_changes_are_all_reported_with_their_fields():
    request = [
        {"kind": "add_edge", "source": "9", "target": "1"},
        {"kind": "add_edge", "source": "1", "target": "2"},
        {"kind": "remove_edge", "source": "2", "target": "4"},
        {"kind": "add_sensor", "node": "1", "row": [1, 0]},
        "add_link",
        {"kind": "remove_sensor", "node": "1", "row": [0, 1, 0, 0, 0]},
        {"kind": "add_sensor", "node": "1", "row": [2, 0, 0, 0, 0]},
        {"kind": "add_edge", "source": "1"},
    ]
    with pytest.raises(ProblemError) as caught:
        candidate_changes(paper_problem("ga"), request)
    fields = [error.field for error in caught.value.errors]
    assert fields == [
        "changes[0].source",
        "changes[1]",
        "changes[2]",
        "changes[3].row",
        "changes[4]",
        "changes[5].row",
        "changes[6].row",  # a multiple of node 1's own row measures nothing new
        "changes[7].target",
    ]
    assert "already in the graph" in caught.value.errors[1].message


def test_applied_changes_give_the_papers_other_cases():
    ga = paper_problem("ga")
    assert set(apply_change(ga, EDGE_24).edges) == set(paper_problem("gb").edges)
    c4 = apply_change(ga, C4_PRIME)
    for mine, paper in zip(c4.C, paper_problem("ga_c4prime").C, strict=True):
        np.testing.assert_array_equal(mine, paper)
    back = apply_change(paper_problem("gb"), EdgeChange(kind="remove_edge", source="2", target="4"))
    assert back.edges == ga.edges


def test_a_measurement_covariance_matrix_follows_the_sensor_rows():
    noise = {"process": 0.01, "measurement": {"4": [[0.3]], "1": 0.1}}
    problem = paper_problem("ga").with_options(DesignOptions(noise=noise))
    grown = apply_change(problem, C4_PRIME)
    np.testing.assert_array_equal(grown.noise.measurement[3], np.diag([0.3, 0.3]))
    shrunk = apply_change(grown, SensorChange(kind="remove_sensor", node="4", row=[0, 0, 0, 1, 0]))
    np.testing.assert_array_equal(shrunk.C[3], [[0, 1, 0, 0, 0]])
    np.testing.assert_array_equal(shrunk.noise.measurement[3], [[0.3]])


# --- floors, ranking and the sentence ------------------------------------------------


def delayed_kalman_floor(problem: Problem, node: int) -> float:
    """tr Cov(x(t) | y_j(τ), τ ≤ t − 1 − d(j, i)) at node i, from the plant augmented with its delayed copies.

    An independent route to the information floor: z(t) = (x(t), x(t−1), …, x(t−D)), sensor j seen through
    copy d(j, i), and the steady-state Kalman predictor of z from one DARE of size n·(D + 1).
    """
    n = problem.n_states
    distances = nx.single_source_shortest_path_length(
        nx.DiGraph(problem.edges).reverse(copy=False), node
    )  # d(j, i) over the nodes j that reach i
    depth = max(distances.values())
    size = n * (depth + 1)
    A = np.zeros((size, size))
    A[:n, :n] = problem.A
    A[n:, :-n] = np.eye(size - n)  # each copy shifts one step down
    Q = np.zeros((size, size))
    Q[:n, :n] = problem.noise.process
    rows, blocks = [], []
    for j, d in distances.items():
        H = np.zeros((problem.C[j].shape[0], size))
        H[:, d * n : (d + 1) * n] = problem.C[j]
        rows.append(H)
        blocks.append(problem.noise.measurement[j])
    P = scipy.linalg.solve_discrete_are(A.T, np.vstack(rows).T, Q, scipy.linalg.block_diag(*blocks))
    return float(np.trace(P[:n, :n]))


def test_the_information_floor_of_a_candidate_is_the_delayed_kalman_floor_summed_over_nodes():
    ga = paper_problem("ga").with_options(DesignOptions(noise=NOISE))
    found = floors(ga)
    independent = [delayed_kalman_floor(ga, i) for i in range(ga.n_nodes)]
    np.testing.assert_allclose(list(found.information_floor_mse.values()), independent, rtol=1e-6)
    assert found.information_floor == pytest.approx(sum(independent), rel=1e-6)
    assert found.rate_floor == 0 and found.loss_floor == pytest.approx(0.01)  # λ = 10, seen by node 2 alone
    noiseless = floors(paper_problem("ga"))
    assert noiseless.information_floor is None and "noise" in noiseless.note


def answer(
    outcome: str, rho: float | None = None, mse: float | None = None, target: str = "4", floor: float | None = None
) -> CandidateResult:
    change = EdgeChange(kind="add_edge", source="2", target=target)
    floors = None if floor is None else Floors(information_floor=floor, rate_floor=0, loss_floor=0.01)
    return CandidateResult(
        change=change, outcome=Outcome(outcome), spectral_radius=rho, mse=mse, message="", floors=floors
    )


def test_rank_puts_verified_gains_first_then_the_objectives_figure_and_keeps_ties_in_order():
    results = [
        answer("not_found", 0.5, target="1"),
        answer("feasible", 0.9, target="3"),
        answer("not_detectable", target="4"),
        answer("feasible", 0.7, target="5"),
        answer("feasible", 0.9, target="6"),
    ]
    assert [r.change.target for r in rank(results, "fastest")] == ["5", "3", "6", "1", "4"]
    by_mse = [answer("feasible", 0.9, 2.0, "1"), answer("feasible", 0.1, None, "3"), answer("feasible", 0.5, 1.0, "5")]
    assert [r.change.target for r in rank(by_mse, "min_variance")] == ["5", "1", "3"]


def test_a_feasible_study_ranks_by_the_floors_never_by_the_rho_of_a_feasibility_design():
    results = [
        answer("feasible", 0.1, target="1", floor=3e8),
        answer("feasible", 0.9, target="3", floor=1e7),
        answer("not_found", 0.05, target="4", floor=1e6),  # verified gains still come first
        answer("feasible", 0.5, target="5", floor=2e7),
    ]
    assert [r.change.target for r in rank(results, "feasible")] == ["3", "5", "1", "4"]
    # without noise the rate floor decides, then the loss floor (the higher, the more loss it allows)
    loose = Floors(rate_floor=0, loss_floor=0.1)
    tight = Floors(rate_floor=0, loss_floor=0.01)
    slow = Floors(rate_floor=0.5, loss_floor=1)
    plain = [
        answer("feasible", 0.1, target="1"),
        answer("feasible", 0.2, target="3"),
        answer("feasible", 0.3, target="5"),
    ]
    graded = [r.model_copy(update={"floors": f}) for r, f in zip(plain, [tight, slow, loose], strict=True)]
    assert [r.change.target for r in rank(graded, "feasible")] == ["5", "1", "3"]


def test_with_lossy_links_fastest_ranks_by_the_loss_margin_and_min_variance_by_the_lossy_mse():
    quick = answer("feasible", 0.1, 1.0, target="1").model_copy(update={"loss_margin": 0.05, "lossy_mse": 9.0})
    tolerant = answer("feasible", 0.6, 2.0, target="3").model_copy(update={"loss_margin": 0.4, "lossy_mse": 3.0})
    assert [r.change.target for r in rank([quick, tolerant], "fastest")] == ["1", "3"]
    assert [r.change.target for r in rank([quick, tolerant], "fastest", lossy=True)] == ["3", "1"]
    assert [r.change.target for r in rank([quick, tolerant], "min_variance")] == ["1", "3"]
    assert [r.change.target for r in rank([quick, tolerant], "min_variance", lossy=True)] == ["3", "1"]


def test_the_sentence_names_the_change_and_what_it_buys():
    base = Figures(outcome=Outcome.NOT_FOUND, spectral_radius=1.2)
    sentence = summarise(base, [answer("feasible", 0.6712), answer("not_found", 1.1)], "fastest")
    assert sentence.startswith("Adding edge 2→4 makes the design feasible: ρ(S) = 0.671")
    assert summarise(base, [answer("feasible", 0.6712)], "feasible").startswith(
        "Adding edge 2→4 makes the design feasible (the base: not_found)."
    )
    feasible_base = Figures(outcome=Outcome.FEASIBLE, spectral_radius=0.8)
    assert "improves ρ(S) from 0.8 to 0.5" in summarise(feasible_base, [answer("feasible", 0.5)], "fastest")
    assert summarise(base, [answer("not_detectable")], "feasible").startswith("No single change")
    same = summarise(feasible_base, [answer("feasible", 0.79999)], "fastest")
    assert same.startswith("No single change improves notably on the base (ρ(S) = 0.8)")


def test_a_feasible_studys_sentence_speaks_of_the_floors_not_of_rho():
    floored = Figures(outcome=Outcome.FEASIBLE, spectral_radius=0.3, floors=Floors(rate_floor=0, loss_floor=0.01))
    with_noise = floored.model_copy(update={"floors": floored.floors.model_copy(update={"information_floor": 1e7})})
    lowered = summarise(with_noise, [answer("feasible", 0.9, floor=2.5e6)], "feasible")
    assert lowered.startswith("Adding edge 2→4 lowers the information floor 4× (1.0·10⁷ → 2.5·10⁶).")
    assert "ρ(S)" not in lowered
    slightly = summarise(with_noise, [answer("feasible", 0.9, floor=9.5e6)], "feasible")
    assert slightly.startswith("Adding edge 2→4 lowers the information floor by 5 % (1.0·10⁷ → 9.5·10⁶).")
    unchanged = answer("feasible", 0.1).model_copy(update={"floors": floored.floors})
    assert summarise(floored, [unchanged], "feasible").startswith(
        "No single change improves notably on the base (rate floor 0, loss floor 0.01)."
    )
    removal = unchanged.model_copy(update={"change": NOT_24})
    assert summarise(floored, [removal], "feasible").startswith(
        "Removing edge 2→4 keeps a verified design and the base's floors (rate floor 0, loss floor 0.01)."
    )


def test_candidate_json_carries_design_id_or_result_only_when_set():
    plain = answer("feasible", 0.5).model_dump(mode="json")
    assert set(plain) == {
        "change",
        "outcome",
        "spectral_radius",
        "mse",
        "loss_margin",
        "lossy_mse",
        "floors",
        "message",
    }
    linked = answer("feasible", 0.5).model_copy(update={"design_id": 17}).model_dump(mode="json")
    assert linked["design_id"] == 17


# --- whole studies -------------------------------------------------------------------


@pytest.fixture(scope="module")
def gb_removals():
    """The study of every edge removal from G_b with noise, in this process; tests read it and none changes it."""
    problem = paper_problem("gb").with_options(DesignOptions(noise=NOISE))
    return problem, study(problem, ["remove_edge"])


def test_removing_edges_of_gb_shows_2_to_4_as_the_only_one_not_essential(gb_removals):
    problem, document = gb_removals
    assert document.status == "succeeded" and document.progress.total == document.progress.done == 6
    assert document.base.outcome is Outcome.FEASIBLE
    spare = [r.change for r in document.results if r.outcome is Outcome.FEASIBLE]
    assert spare == [NOT_24]
    assert all(r.outcome is Outcome.NOT_DETECTABLE for r in document.results[1:])
    assert document.best.change == spare[0]
    assert verified(problem, spare[0], document.best)
    assert "Not essential: edge 2→4." in document.summary
    assert "Essential (removing it loses the design): edge 1→2; edge 2→3; edge 3→4" in document.summary


def test_removing_2_to_4_keeps_a_design_but_raises_the_information_floor_100_times(gb_removals):
    problem, document = gb_removals
    ga = apply_change(problem, NOT_24)
    before = sum(delayed_kalman_floor(problem, i) for i in range(problem.n_nodes))
    after = sum(delayed_kalman_floor(ga, i) for i in range(ga.n_nodes))
    assert after / before >= 50  # node 1 hears of λ = 10 four hops after node 2, not three: one more step of |λ|² = 100
    assert document.base.floors.information_floor == pytest.approx(before, rel=1e-6)
    assert document.best.floors.information_floor == pytest.approx(after, rel=1e-6)
    assert document.summary.startswith(
        "Removing edge 2→4 keeps a verified design but raises the information floor 100× (1.0·10⁷ → 1.0·10⁹)."
    )
    # a removal the analysis refuses has no finite information floor, but it has the other floors
    refused = document.results[1]
    assert refused.outcome is Outcome.NOT_DETECTABLE and refused.floors.information_floor is None
    assert refused.floors.note and refused.floors.loss_floor == pytest.approx(0.01)
    # every candidate's design MSE (where there is one) stays above its floor
    for result in [document.base, *document.results]:
        if result.mse is not None:
            assert result.mse >= result.floors.information_floor * (1 - 1e-6)


def test_every_sensor_of_the_example_is_essential_and_no_sdp_is_run(monkeypatch):
    designs = []
    real_design = study_module.design

    def counted(problem, **kwargs):
        designs.append(problem)
        return real_design(problem, **kwargs)

    monkeypatch.setattr(study_module, "design", counted)
    document = study(paper_problem("gb"), ["remove_sensor"])
    assert len(designs) == 1  # the base only: each candidate is answered by the analysis
    assert [r.outcome for r in document.results] == [Outcome.NOT_DETECTABLE] * 5
    assert document.best is None
    assert "not detectable" in document.results[0].message
    assert "Not essential: none." in document.summary
    for node in "12345":
        assert f"node {node}'s sensor of x_{node}" in document.summary


def test_a_network_that_is_not_jointly_detectable_is_told_which_sensor_to_add():
    # G_a without node 2's sensor: nobody sees x_2 (λ = 10).
    ga = paper_problem("ga")
    blind = apply_change(ga, SensorChange(kind="remove_sensor", node="2", row=[0, 1, 0, 0, 0]))
    document = study(blind, ["add_sensor"])
    assert document.base.outcome is Outcome.NOT_DETECTABLE
    assert document.best is not None and document.best.change.row == [0, 1, 0, 0, 0]
    assert document.summary.startswith(describe(document.best.change).capitalize())
    assert verified(blind, document.best.change, document.best)
    working = {r.change.node for r in document.results if r.outcome is Outcome.FEASIBLE}
    assert "2" in working  # giving node 2 its sensor back is G_a, feasible with the default start
    others = [r for r in document.results if r.change.row != [0, 1, 0, 0, 0]]
    assert all(r.outcome is Outcome.NOT_DETECTABLE for r in others)


def test_a_pool_of_two_gives_the_same_ranking_as_one_process(gb_removals):
    problem, alone = gb_removals
    progress = []
    pooled = study(problem, ["remove_edge"], workers=2, on_result=lambda r, p: progress.append(p.done))
    assert progress == list(range(1, 7))
    assert [r.change for r in pooled.results] == [r.change for r in alone.results]
    assert [r.outcome for r in pooled.results] == [r.outcome for r in alone.results]
    assert pooled.base == alone.base
    assert [r.floors for r in pooled.results] == [r.floors for r in alone.results]
    assert pooled.summary == alone.summary


def test_a_study_stops_when_asked_and_can_keep_figures_only():
    finished = []
    removal = [{"kind": "remove_edge", "source": "2", "target": "4"}, "remove_edge"]  # 2→4 first, then the rest
    document = study(
        paper_problem("gb"),
        removal,
        on_result=lambda r, p: finished.append(r),
        should_stop=lambda: bool(finished),
        keep_results=False,
    )
    assert document.status == "cancelled"
    assert document.progress.done == 1 and document.progress.total == 6  # the repeat of 2→4 is dropped
    assert document.best.outcome is Outcome.FEASIBLE and document.best.result is None


def test_the_progress_line_names_the_change_its_figure_and_its_floors():
    line = progress_line(answer("feasible", 0.6712), Progress(done=3, total=35))
    assert line == "[3/35] adding edge 2→4: feasible, ρ(S) = 0.671"
    floored = progress_line(answer("feasible", 0.6712, floor=1.001e9), Progress(done=3, total=35))
    assert floored == "[3/35] adding edge 2→4: feasible, ρ(S) = 0.671, information floor 1.0·10⁹, loss floor 0.01"


def test_the_progress_line_reads_the_same_from_the_json_a_service_returns():
    floored = Floors(rate_floor=0, loss_floor=0.1)
    result = CandidateResult(
        change=C4_PRIME, outcome=Outcome.FEASIBLE, spectral_radius=0.49, mse=2.5, message="", floors=floored
    )
    served = {**result.model_dump(mode="json"), "design_id": 7}
    line = progress_line(served, {"done": 1, "total": 2})
    assert line == progress_line(result, Progress(done=1, total=2))
    assert (
        line == "[1/2] adding a sensor of x_2 at node 4: feasible, ρ(S) = 0.49, MSE = 2.5, rate floor 0, loss floor 0.1"
    )


def test_chart_labels_name_the_change_in_words_not_a_sign():
    assert [label(EDGE_24), label(NOT_24)] == ["add 2→4", "remove 2→4"]
    unit = SensorChange(kind="remove_sensor", node="4", row=[1, 0, 0, 0, 0])
    assert [label(C4_PRIME), label(unit)] == ["add x_2 at 4", "remove x_1 at 4"]
    assert label(SensorChange(kind="add_sensor", node="3", row=[0, 0, 1, 1, 0])) == "add [0, 0, 1, 1, 0] at 3"
    assert label(NOT_24.model_dump()) == "remove 2→4"  # the JSON form, as the chart reads it


def test_an_unknown_objective_is_refused():
    with pytest.raises(ProblemError) as caught:
        study(paper_problem("ga"), ["add_edge"], "quickest")
    assert caught.value.errors[0].field == "objective"


def test_min_variance_needs_noise_before_anything_runs():
    with pytest.raises(ProblemError) as caught:
        study(paper_problem("ga"), ["add_edge"], "min_variance")
    assert caught.value.errors[0].field == "options.noise"


def test_the_ranking_chart_renders_from_the_json_document(gb_removals):
    _, document = gb_removals
    png = ranking_plot(document.model_dump(mode="json"))
    assert png.startswith(b"\x89PNG")
    assert b"<svg" in ranking_plot(document, format="svg")


# --- the paper's story ---------------------------------------------------------------


@pytest.mark.slow
def test_with_the_papers_start_the_papers_two_changes_make_algorithm_1_succeed(paper_story):
    # Algorithm 1 from the LMI start finds no gains on G_a; the paper recovers feasibility
    # with edge 2→4 (G_b) or with C4′. Each run is minutes of CCL iterations, so the study
    # is restricted to those two (the fast tests above cover larger candidate lists), and
    # it runs once per session (conftest.paper_story); the next test reads its G_b design.
    problem, document = paper_story.problem, paper_story.document
    assert problem.options == DesignOptions(start="lmi") and problem.edges == paper_problem("ga").edges
    studied = [r.change for r in document.results]
    assert document.status == "succeeded" and len(studied) == 2 and EDGE_24 in studied and C4_PRIME in studied
    assert document.base.outcome is not Outcome.FEASIBLE
    working = [r.change for r in document.results if r.outcome is Outcome.FEASIBLE]
    assert EDGE_24 in working and C4_PRIME in working
    assert "makes the design feasible" in document.summary
    assert verified(problem, document.best.change, document.best)


@pytest.mark.slow
def test_paper_algorithm_1_finds_gains_for_gb(paper_story):
    # G_b is G_a with edge 2→4, so its design from the paper's start is the 2→4 candidate of
    # the paper's study: minutes of CCL iterations, run once (this module holds every test that reads the study,
    # so that a parallel run computes it on one worker only).
    problem, result = paper_story.gb()
    paper = paper_problem("gb")
    assert np.array_equal(problem.A, paper.A)
    assert all(np.array_equal(mine, theirs) for mine, theirs in zip(problem.C, paper.C, strict=True))
    assert problem.node_ids == paper.node_ids and set(problem.edges) == set(paper.edges)
    assert problem.options == DesignOptions(start="lmi")
    assert result.start == "lmi"
    assert result.outcome is Outcome.FEASIBLE
    assert result.stop_reason in (StopReason.NMI, StopReason.TOLERANCE)
    assert result.iterations > 1
    assert_honest(result)
    assert_lemma_1(result, problem)
    assert [r.index for r in result.history] == list(range(result.iterations + 1))
    assert_errors_vanish(problem, result.gains)
