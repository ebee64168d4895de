"""Convergence and error plots: valid PNG/SVG of the requested size, one line per node, log scales."""

from __future__ import annotations

import io
import itertools
import json
import struct
import subprocess
import sys
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from matplotlib.image import imread

from dse_cli.main import main
from dse_cli.output import EXIT_INVALID, EXIT_OK
from dse_engine import IterationRecord, SimulationResult, convergence_plot, error_plot, simulate
from dse_engine.io.plot_sizes import DEFAULT_HEIGHT, PIXEL_RANGE
from dse_engine.io.plots import convergence_figure, error_figure, ranking_figure, ranking_height, ranking_plot

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SVG_ROOT = "{http://www.w3.org/2000/svg}svg"
SIZES = [(800, 500, 100), (333, 217, 72), (1001, 299, 150)]


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, which the PNG standard puts first."""
    assert data[:8] == PNG_SIGNATURE
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    return struct.unpack(">II", data[16:24])


def svg_root(data: bytes) -> ET.Element:
    root = ET.fromstring(data)
    assert root.tag == SVG_ROOT
    return root


def record(index: int, objective: float | None, gap: float) -> IterationRecord:
    return IterationRecord(
        index=index,
        objective=objective,
        complementarity_gap=gap,
        spectral_radius=0.9,
        nmi_max_eigenvalue=-1e-3,
        solver_status="optimal",
        seconds=0.1,
    )


def one_simulation(norms: list[list[float]], node_ids: tuple[str, ...]) -> SimulationResult:
    array = np.array(norms, dtype=np.float64)
    return SimulationResult(steps=array.shape[0] - 1, node_ids=node_ids, error_norms=array)


@pytest.fixture(scope="module")
def gb_simulation(paper_designs) -> SimulationResult:
    problem, result = paper_designs("gb")
    return simulate(problem, result.gains, 60, seed=0)


# --- error plot -----------------------------------------------------------------------------


def test_error_figure_has_one_line_per_node_with_the_error_norms(gb_simulation):
    figure = error_figure(gb_simulation)
    (axes,) = figure.axes
    lines = axes.get_lines()
    assert [line.get_label() for line in lines] == list(gb_simulation.node_ids) == ["1", "2", "3", "4", "5"]
    assert axes.get_yscale() == "log"
    for i, line in enumerate(lines):
        np.testing.assert_array_equal(line.get_xdata(), np.arange(61))
        np.testing.assert_array_equal(line.get_ydata(), gb_simulation.error_norms[:, i])
    # G_b's observer converges (the paper's Fig. 3(b)): every node's error shrinks by orders of magnitude.
    assert np.all(gb_simulation.error_norms[-1] < 1e-6 * gb_simulation.error_norms[0])
    assert [text.get_text() for text in axes.get_legend().get_texts()] == list(gb_simulation.node_ids)


@pytest.mark.parametrize(("width", "height", "dpi"), SIZES)
def test_error_plot_png_has_the_requested_pixels(gb_simulation, width, height, dpi):
    data = error_plot(gb_simulation, width=width, height=height, dpi=dpi)
    assert png_size(data) == (width, height)
    assert imread(io.BytesIO(data), format="png").shape[:2] == (height, width)


@pytest.mark.parametrize(("width", "height", "dpi"), SIZES)
def test_error_plot_svg_has_the_requested_size(gb_simulation, width, height, dpi):
    root = svg_root(error_plot(gb_simulation, format="svg", width=width, height=height, dpi=dpi))
    assert (root.get("width"), root.get("height")) == (f"{width}px", f"{height}px")
    _, _, box_width, box_height = map(float, root.get("viewBox").split())
    assert box_width / box_height == pytest.approx(width / height, rel=1e-3)
    assert len(root.findall(".//{http://www.w3.org/2000/svg}path")) > 0


def test_zero_and_infinite_errors_are_left_out_of_the_log_scale():
    simulation = one_simulation([[1.0, 2.0], [0.1, np.inf], [0.0, np.nan]], ("a", "b"))
    figure = error_figure(simulation)
    a, b = figure.axes[0].get_lines()
    np.testing.assert_array_equal(a.get_ydata(), [1.0, 0.1, np.nan])
    np.testing.assert_array_equal(b.get_ydata(), [2.0, np.nan, np.nan])
    assert "3 value(s) equal to 0 or not finite" in figure.axes[0].texts[0].get_text()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert png_size(error_plot(simulation)) == (800, 500)


def test_many_nodes_get_distinct_colours_and_no_legend():
    ids = tuple(f"n{i}" for i in range(20))
    figure = error_figure(one_simulation(np.ones((3, 20)).tolist(), ids))
    axes = figure.axes[0]
    assert len(axes.get_lines()) == 20 and axes.get_legend() is None
    assert "20 nodes" in axes.get_title()
    assert len({tuple(np.atleast_1d(line.get_color())) for line in axes.get_lines()}) == 20


@pytest.fixture(scope="module")
def continuous_design():
    """The two-state continuous-time plant of test_continuous.py, sampled with h = 0.1 s, and its design."""
    from test_continuous import H, continuous_document

    from dse_engine import design, parse_problem

    problem = parse_problem(continuous_document())
    result = design(problem)
    assert result.feasible, result.message
    return problem, result, H


def test_the_time_axis_of_a_continuous_time_plant_is_in_seconds(continuous_design, gb_simulation):
    problem, result, h = continuous_design
    axes = error_figure(simulate(problem, result.gains, 30, seed=0)).axes[0]
    assert axes.get_xlabel() == f"time t = k·h [s] (h = {h:g} s)"
    np.testing.assert_allclose(axes.get_lines()[0].get_xdata(), np.arange(31) * h, rtol=1e-12)
    discrete = error_figure(gb_simulation).axes[0]  # a discrete-time plant keeps its steps
    assert discrete.get_xlabel() == "step t"
    np.testing.assert_array_equal(discrete.get_lines()[0].get_xdata(), np.arange(61))


def test_a_comparison_plot_names_its_band_under_any_title_and_its_time_in_seconds(continuous_design):
    from dse_engine import ComparisonOptions, compare, comparison_plot
    from dse_engine.io.plots import COMPARISON_BAND, comparison_figure

    problem, result, h = continuous_design
    comparison = compare(problem, {"design": result.gains}, ComparisonOptions(steps=20, runs=4))
    axes = comparison_figure(comparison, title="Design 7 against the Kalman baselines").axes[0]
    assert axes.get_title() == f"Design 7 against the Kalman baselines ({COMPARISON_BAND})"
    assert COMPARISON_BAND == "band: 5th–95th percentile over runs"
    assert axes.get_xlabel() == f"time t = k·h [s] (h = {h:g} s)"
    np.testing.assert_allclose(axes.get_lines()[0].get_xdata(), np.arange(21) * h, rtol=1e-12)
    assert COMPARISON_BAND.encode() in comparison_plot(comparison, format="svg")


# --- convergence plot -----------------------------------------------------------------------


def test_convergence_figure_shows_the_excess_objective_and_the_gap_on_log_scales():
    history = [record(0, None, 5.0), record(1, 60.0, 1.0), record(2, 52.0, 0.1), record(3, 50.5, 1e-4)]
    figure = convergence_figure(history, 50.0)
    rate_axes, objective_axes, gap_axes = figure.axes
    assert rate_axes.get_title() == "Convergence of Algorithm 1"
    assert objective_axes.get_yscale() == gap_axes.get_yscale() == "log"
    (objective,) = objective_axes.get_lines()
    (gap,) = gap_axes.get_lines()
    np.testing.assert_array_equal(objective.get_xdata(), [0, 1, 2, 3])
    np.testing.assert_array_equal(objective.get_ydata(), [np.nan, 10.0, 2.0, 0.5])
    np.testing.assert_array_equal(gap.get_ydata(), [5.0, 1.0, 0.1, 1e-4])
    assert not objective_axes.texts and not gap_axes.texts
    # ρ(S) is 0.9 on every row: one tick, said to be constant, not a log axis of rounding.
    assert [label.get_text() for label in rate_axes.get_yticklabels()] == ["0.9"]
    assert "constant within rounding: 0.9" in rate_axes.texts[0].get_text()


def test_objectives_at_or_below_the_bound_are_noted_not_plotted():
    history = [record(0, None, 1.0), record(1, 51.0, 0.5), record(2, 50.0, 0.0), record(3, 50.0 - 1e-9, 1e-7)]
    figure = convergence_figure(history, 50.0)
    _, objective_axes, gap_axes = figure.axes
    np.testing.assert_array_equal(objective_axes.get_lines()[0].get_ydata(), [np.nan, 1.0, np.nan, np.nan])
    assert "2 value(s) ≤ 0" in objective_axes.texts[0].get_text()
    np.testing.assert_array_equal(gap_axes.get_lines()[0].get_ydata(), [1.0, 0.5, np.nan, 1e-7])
    assert "1 value(s) ≤ 0" in gap_axes.texts[0].get_text()


def test_a_single_start_row_is_one_point_on_an_integer_axis(paper_designs):
    _, result = paper_designs("gb")  # the block-diagonal start is already complementary: one row, no J
    (start,) = result.history
    assert start.program == "block_diagonal" and start.objective > 0  # Σ tr Q_i, not a J_k
    figure = convergence_figure(result)
    rate_axes, objective_axes = figure.axes  # no CCL step: no ‖QP − I‖ panel
    assert rate_axes.get_title() == "Design history: block diagonal"
    np.testing.assert_array_equal(rate_axes.get_lines()[0].get_ydata(), [start.spectral_radius])
    np.testing.assert_array_equal(objective_axes.get_lines()[0].get_ydata(), [start.objective])
    assert [t.get_text() for t in objective_axes.get_legend().get_texts()] == ["SDP value: block_diagonal"]
    assert objective_axes.get_xlim() == (-0.5, 0.5) and list(objective_axes.get_xticks()) == [0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert png_size(convergence_plot(result)) == (800, 500)


def fastest_history() -> list[IterationRecord]:
    """The shape of a fastest design's history on G_b: the start, rate descent, bisection, polish; every
    ‖QP − I‖ at rounding (1.1·10⁻¹⁶ give or take an ulp)."""

    def row(index: int, program: str, objective: float | None, rho: float, gap: float | None) -> IterationRecord:
        return IterationRecord(
            index=index,
            program=program,
            objective=objective,
            complementarity_gap=gap,
            spectral_radius=rho,
            nmi_max_eigenvalue=-1e-3,
            solver_status="optimal",
            seconds=0.1,
        )

    gaps = [1.1102230246251568e-16, 1.1102230246251565e-16, 1.110223025865103e-16, 1.1102230247937753e-16]
    return [
        row(0, "block_diagonal", 1.007e6, 0.6666, gaps[0]),
        row(1, "rate_descent", 1.0, 0.4486, gaps[1]),
        row(2, "rate_descent", 0.5, 0.0526, gaps[2]),
        row(3, "bisection", 0.25, 0.0195, gaps[3]),
        row(4, "polish", 9.7e-5, 9.7e-5, None),
    ]


def test_a_fastest_history_is_drawn_under_its_own_programs():
    """Not "Convergence of Algorithm 1", no empty panel, no ‖QP − I‖ of rounding noise: ρ(S) of each row and
    the objective of each program, named."""
    figure = convergence_figure(fastest_history())
    rate_axes, objective_axes = figure.axes
    assert rate_axes.get_title() == "Design history: block diagonal, rate descent, bisection, polish"
    assert rate_axes.get_yscale() == "log" and objective_axes.get_yscale() == "log"
    np.testing.assert_array_equal(rate_axes.get_lines()[0].get_ydata(), [0.6666, 0.4486, 0.0526, 0.0195, 9.7e-5])
    sdp, rate = objective_axes.get_lines()
    np.testing.assert_array_equal(sdp.get_ydata(), [1.007e6, np.nan, np.nan, np.nan, np.nan])
    np.testing.assert_array_equal(rate.get_ydata(), [np.nan, 1.0, 0.5, 0.25, np.nan])  # the polish's is its ρ(S)
    legend = [t.get_text() for t in objective_axes.get_legend().get_texts()]
    assert legend == ["SDP value: block_diagonal", "λ asked (rate programs): rate_descent, bisection"]
    texts = [t.get_text() for axes in figure.axes for t in axes.texts]
    assert not any("only the start" in text or "Algorithm 1" in text for text in texts)
    assert png_size(convergence_plot(fastest_history())) == (800, 500)


def test_rounding_noise_is_one_tick_never_a_spike():
    """A CCL history whose ‖QP − I‖ sits at 1.1·10⁻¹⁶: one tick label, a note, no seven identical labels."""
    history = [
        record(k, 60.0 - k if k else None, gap)
        for k, gap in enumerate(r.complementarity_gap for r in fastest_history()[:4])
    ]
    figure = convergence_figure(history, 50.0)
    gap_axes = figure.axes[2]
    figure.canvas.draw()
    labels = [label.get_text() for label in gap_axes.get_yticklabels()]
    assert labels == ["1.11022e-16"] and gap_axes.get_yscale() == "linear"
    assert "constant within rounding" in gap_axes.texts[0].get_text()


@pytest.mark.parametrize(("width", "height", "dpi"), SIZES)
def test_convergence_plot_in_both_formats_has_the_requested_size(width, height, dpi):
    history = [record(0, None, 5.0), record(1, 60.0, 1.0), record(2, 52.0, 0.1)]
    assert png_size(convergence_plot(history, 50.0, width=width, height=height, dpi=dpi)) == (width, height)
    root = svg_root(convergence_plot(history, 50.0, format="svg", width=width, height=height, dpi=dpi))
    assert (root.get("width"), root.get("height")) == (f"{width}px", f"{height}px")


def test_the_lower_bound_comes_from_the_result(paper_designs):
    _, result = paper_designs("gb")
    assert result.objective_lower_bound == 2 * 5 * 5
    history = [record(0, None, 5.0), record(1, 60.0, 1.0)]
    result = type(result)(outcome=result.outcome, history=history, objective_lower_bound=50.0)
    np.testing.assert_array_equal(convergence_figure(result).axes[1].get_lines()[0].get_ydata(), [np.nan, 10.0])


def test_bad_arguments_are_value_errors():
    history = [record(0, None, 5.0), record(1, 60.0, 1.0)]
    with pytest.raises(ValueError, match="history is empty"):
        convergence_plot([], 50.0)
    with pytest.raises(ValueError, match="lower_bound"):
        convergence_plot(history)
    with pytest.raises(ValueError, match="format must be one of png, svg"):
        convergence_plot(history, 50.0, format="jpg")
    with pytest.raises(ValueError, match="width must be between"):
        error_plot(one_simulation([[1.0]], ("a",)), width=10)
    with pytest.raises(ValueError, match="dpi must be between"):
        error_plot(one_simulation([[1.0]], ("a",)), dpi=0)


def test_rendering_never_imports_pyplot():
    """No pyplot means no backend was chosen or switched and no global figure exists (safe in a server)."""
    code = (
        "import sys; from dse_engine import IterationRecord, convergence_plot;"
        "history = [IterationRecord(index=0, objective=None, complementarity_gap=1.0, spectral_radius=0.5,"
        " nmi_max_eigenvalue=-1.0, solver_status='optimal', seconds=0.0)];"
        "convergence_plot(history, 2.0); convergence_plot(history, 2.0, format='svg');"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- dse plot -------------------------------------------------------------------------------


def test_dse_plot_convergence_writes_a_png(gb_files, tmp_path):
    output = tmp_path / "convergence.png"
    assert main(["plot", "convergence", str(gb_files[1]), "--output", str(output)]) == EXIT_OK
    assert png_size(output.read_bytes()) == (800, 500)


def test_dse_plot_convergence_of_a_longer_history_writes_an_svg(tmp_path):
    history = [record(0, None, 5.0), record(1, 60.0, 1.0), record(2, 52.0, 0.1)]
    result = tmp_path / "result.json"
    document = {"outcome": "not_found", "objective_lower_bound": 50.0, "history": [r.to_dict() for r in history]}
    result.write_text(json.dumps(document), encoding="utf-8")
    output = tmp_path / "convergence.svg"
    assert main(["plot", "convergence", str(result), "-o", str(output), "--width", "640", "--height", "480"]) == 0
    assert svg_root(output.read_bytes()).get("width") == "640px"


def test_dse_plot_errors_writes_png_and_svg(gb_files, tmp_path):
    png, svg = tmp_path / "errors.png", tmp_path / "errors.svg"
    assert main(["plot", "errors", *map(str, gb_files), "--steps", "40", "--output", str(png), "--dpi", "80"]) == 0
    assert png_size(png.read_bytes()) == (800, 500)
    assert main(["plot", "errors", *map(str, gb_files), "--output", str(svg), "--width", "1200"]) == EXIT_OK
    assert svg_root(svg.read_bytes()).get("width") == "1200px"


def test_dse_plot_refuses_unknown_formats_and_empty_histories(gb_files, tmp_path, capsys):
    assert main(["plot", "errors", *map(str, gb_files), "--output", str(tmp_path / "e.jpg")]) == EXIT_INVALID
    assert "must end in .png or .svg" in capsys.readouterr().err
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"outcome": "not_detectable", "history": []}), encoding="utf-8")
    assert main(["plot", "convergence", str(empty), "--output", str(tmp_path / "c.png")]) == EXIT_INVALID
    assert "no iteration history to plot (outcome: not_detectable)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["plot", "convergence", str(empty), "--output", str(tmp_path / "c.png"), "--width", "5"])


def test_a_start_with_an_exact_complementary_point_still_renders():
    # A scalar block-diagonal design has P = Q⁻¹ exactly: ‖QP − I‖ = 0, which a log axis cannot show.
    history = [record(0, None, 0.0)]
    image = convergence_plot(history, 4.0, format="png", width=200, height=150)
    assert image.startswith(b"\x89PNG")
    figure = convergence_figure(history, 4.0)
    assert "1 value(s) ≤ 0 not shown" in figure.axes[2].texts[0].get_text()


# --- study ranking --------------------------------------------------------------------------


def many_candidates(count: int) -> dict:
    """A study document (its JSON form) with ``count`` feasible candidates ranked by their floors."""
    results = [
        {
            "change": {"kind": "add_edge", "source": str(i % 7 + 1), "target": str(i // 7 + 1)},
            "outcome": "feasible",
            "spectral_radius": 0.5,
            "floors": {"information_floor": 1e5 * (i + 1)},
        }
        for i in range(count)
    ]
    base = {"outcome": "feasible", "spectral_radius": 0.66, "floors": {"information_floor": 1e7}}
    return {"objective": "feasible", "results": results, "base": base}


@pytest.mark.parametrize("dpi", [72, 100, 150])
def test_a_ranking_of_35_candidates_has_readable_labels_and_a_legend_off_the_bars(dpi):
    figure = ranking_figure(many_candidates(35), dpi=dpi)
    figure.canvas.draw()
    (axes,) = figure.axes
    labels = axes.get_yticklabels()
    assert len(labels) == 35
    eight_points = 8 * dpi / 72  # in pixels
    assert min(label.get_fontsize() for label in labels) >= 8
    boxes = sorted((label.get_window_extent() for label in labels), key=lambda box: box.y0)
    assert min(box.height for box in boxes) >= 0.9 * eight_points  # drawn that tall, not shrunk
    assert all(lower.y1 <= upper.y0 + 0.5 for lower, upper in itertools.pairwise(boxes))  # no two overlap
    assert figure.get_size_inches()[1] * dpi > DEFAULT_HEIGHT  # the figure grew to hold them
    legend = axes.get_legend().get_window_extent()
    bars = [patch.get_window_extent() for patch in axes.patches]
    assert len(bars) == 35 and not any(legend.overlaps(bar) for bar in bars)
    assert legend.y0 >= axes.get_window_extent().y1 - 0.5  # above the axes, not on them
    png = ranking_plot(many_candidates(35), dpi=dpi)
    assert png_size(png) == (800, round(figure.get_size_inches()[1] * dpi))


def test_a_short_ranking_keeps_the_requested_size():
    assert png_size(ranking_plot(many_candidates(5))) == (800, 500)
    assert ranking_height(40, 500, 100) == ranking_height(60, 500, 100) <= PIXEL_RANGE[1]
