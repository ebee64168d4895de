"""A design computes each figure of a set of gains once (:class:`dse_engine.checks.evaluation.Evaluation`), and
what the user did not ask for (the loss margin) not at all."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dse_engine import DesignOptions, design, error_matrix, paper_problem
from dse_engine.checks import evaluation
from dse_engine.checks.evaluation import Evaluation
from dse_engine.checks.loss import loss_margin
from dse_engine.checks.second_moment import SecondMoment

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from problems import lossy_ring_problem, ring_problem

NOISE = {"process": 0.01, "measurement": 0.1}


class Counts:
    """Calls of the functions that compute a design's figures, by the matrix (and loss) they were computed for."""

    def __init__(self) -> None:
        self.stein: dict[bytes, int] = {}  # Stein solves, by the matrix solved for (S or S/λ)
        self.covariance: dict[bytes, int] = {}  # steady-state covariances without loss, by S
        self.moment: dict[bytes, int] = {}  # second-moment maps built, by S
        self.radius: dict[tuple[bytes, bytes], int] = {}  # ρ(T_p) evaluations, by S and the loss probabilities

    @staticmethod
    def add(counts: dict, key) -> None:
        counts[key] = counts.get(key, 0) + 1

    def install(self, patch: pytest.MonkeyPatch) -> None:
        stein, covariance = evaluation.lyapunov_certificate, evaluation.steady_state_covariance
        build, radius = SecondMoment.__init__, SecondMoment.spectral_radius

        def counted_stein(S, *args, **kwargs):
            self.add(self.stein, S.tobytes())
            return stein(S, *args, **kwargs)

        def counted_covariance(S, *args, **kwargs):
            self.add(self.covariance, S.tobytes())
            return covariance(S, *args, **kwargs)

        def counted_build(moment, problem, S):
            self.add(self.moment, S.tobytes())
            build(moment, problem, S)

        def counted_radius(moment, loss, *args, **kwargs):
            self.add(self.radius, (moment.S.tobytes(), np.asarray(loss).tobytes()))
            return radius(moment, loss, *args, **kwargs)

        # every module that bound them by name (the synthesis stages import the Stein certificate too)
        replaced = {id(stein): counted_stein, id(covariance): counted_covariance}
        for module in [m for name, m in sys.modules.items() if name.startswith("dse_engine") and m is not None]:
            for name in ("lyapunov_certificate", "steady_state_covariance"):
                if id(module.__dict__.get(name)) in replaced:
                    patch.setattr(module, name, replaced[id(module.__dict__[name])])
        patch.setattr(SecondMoment, "__init__", counted_build)
        patch.setattr(SecondMoment, "spectral_radius", counted_radius)

    def assert_once(self) -> None:
        """No figure computed twice for the same gains."""
        for counts in (self.stein, self.covariance, self.moment, self.radius):
            assert max(counts.values(), default=1) == 1, counts.values()


def counted_design(problem, options: DesignOptions | None = None):
    counts = Counts()
    with pytest.MonkeyPatch.context() as patch:
        counts.install(patch)
        result = design(problem, options)
    assert result.feasible, result.message
    return result, counts, error_matrix(problem, result.numeric_gains(problem)).tobytes()


def test_the_default_design_of_g_b_computes_each_figure_once_and_no_loss_margin():
    problem = paper_problem("gb")
    result, counts, final = counted_design(problem)
    counts.assert_once()
    assert counts.stein[final] == 1
    assert counts.moment == {} and counts.radius == {}  # no link_loss, no margin asked for: no second moment
    assert result.performance.loss_margin is None
    assert "options.loss_margin = true" in result.performance.loss_note
    assert result.performance.loss_floor == pytest.approx(0.01)


def test_the_loss_margin_asked_for_builds_one_second_moment_and_evaluates_each_probability_once():
    problem = paper_problem("gb")
    result, counts, final = counted_design(problem, DesignOptions(loss_margin=True, noise=NOISE))
    counts.assert_once()
    assert counts.moment == {final: 1} and counts.covariance[final] == 1
    assert 3 <= sum(counts.radius.values()) <= 15  # the grid, then Brent's method
    assert result.performance.loss_margin == pytest.approx(0.0099, abs=1e-3)
    assert result.performance.loss_margin == loss_margin(problem, result.numeric_gains(problem)).value


@pytest.mark.parametrize("objective", ["feasible", "fastest", "min_variance"])
def test_a_lossy_design_evaluates_each_gains_second_moment_once(objective):
    """The exact test the outcome rests on, the candidates' comparison, the certificate, ρ(T_p) and the lossy MSE
    performance reports and the loss margin all read the same Evaluation."""
    problem = lossy_ring_problem(3)
    options = DesignOptions(link_loss=0.6, objective=objective, noise={"process": 1.0, "measurement": 0.1})
    result, counts, final = counted_design(problem, options)
    counts.assert_once()
    lossy = np.full(len(problem.edges), 0.6).tobytes()
    assert counts.moment[final] == 1 and counts.radius[final, lossy] == 1
    assert result.performance.loss_margin > 0.6


def test_an_evaluation_computes_a_figure_when_first_read_and_keeps_it():
    problem = paper_problem("gb").with_options(DesignOptions(noise=NOISE, link_loss=0.001))
    gains = design(paper_problem("gb")).numeric_gains(problem)
    counts = Counts()
    with pytest.MonkeyPatch.context() as patch:
        counts.install(patch)
        figures = Evaluation(problem, gains)
        assert counts.stein == {} and counts.moment == {}  # nothing before it is read
        first = (figures.stein(), figures.covariance(), figures.mean_square_radius, figures.lossy_mse()[0])
        again = (figures.stein(), figures.covariance(), figures.mean_square_radius, figures.lossy_mse()[0])
        margin = figures.loss_margin()
        assert figures.loss_margin() is margin
    assert all(a is b for a, b in zip(first, again, strict=True))
    counts.assert_once()
    assert figures.mean_square_radius < 1 and margin.value == pytest.approx(0.0099, abs=1e-3)


@pytest.fixture(scope="module")
def ring400():
    """One default design of the 40-node, 10-state ring (N·n_x = 400), counted."""
    return (problem := ring_problem(40, 10)), *counted_design(problem)


@pytest.mark.slow
def test_the_default_design_at_400_states_computes_each_figure_once_and_no_loss_margin(ring400):
    problem, result, counts, final = ring400
    assert problem.stacked_states == 400
    counts.assert_once()
    assert counts.stein[final] == 1
    assert counts.moment == {} and counts.radius == {}
    assert result.performance.loss_margin is None and "options.loss_margin" in result.performance.loss_note
