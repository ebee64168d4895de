"""Pictures of a design: Algorithm 1's convergence and the estimation errors (the paper's Fig. 3).

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas, never
through pyplot, so nothing global (the backend, the current figure) changes and
threads may render at once, as in a web server. ``*_figure`` functions return the
figure for inspection or further drawing; ``*_plot`` functions render it to bytes.

Sizes are in pixels: a PNG is exactly ``width``×``height`` pixels at ``dpi``; an SVG
has ``width="<width>px"`` and ``height="<height>px"`` and shows the same drawing,
scaled through its viewBox.

Log scales cannot show values ≤ 0 (an objective at the bound within solver
accuracy, an error that reached exactly zero) or non-finite ones (an overflow):
they are left out, the line breaks there, and a note on the axes says so.
"""

from __future__ import annotations

import io
import re
from collections.abc import Sequence

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from dse_engine.baselines.comparison import ComparisonResult
from dse_engine.errors import PlotError
from dse_engine.io.plot_sizes import (
    DEFAULT_DPI,
    DEFAULT_HEIGHT,
    DEFAULT_WIDTH,
    DPI_RANGE,
    FORMATS,
    PIXEL_RANGE,
    PlotFormat,
)
from dse_engine.simulation.deterministic import SimulationResult
from dse_engine.synthesis.result import DesignResult, IterationRecord

MAX_LEGEND_ENTRIES = 12  # more nodes than this: no legend, the title gives the count


def _check_size(width: int, height: int, dpi: float) -> None:
    low, high = PIXEL_RANGE
    for name, value in (("width", width), ("height", height)):
        if not low <= value <= high:
            raise PlotError(f"{name} must be between {low} and {high} pixels, got {value}")
    if not DPI_RANGE[0] <= dpi <= DPI_RANGE[1]:
        raise PlotError(f"dpi must be between {DPI_RANGE[0]} and {DPI_RANGE[1]}, got {dpi}")


def _check_format(format: str) -> None:
    if format not in FORMATS:
        raise PlotError(f"format must be one of {', '.join(FORMATS)}, got '{format}'")


def _figure(width: int, height: int, dpi: float) -> Figure:
    _check_size(width, height, dpi)
    figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _positive(values: Sequence[float | None]) -> tuple[np.ndarray, int]:
    """``values`` as floats with None, ≤ 0 and non-finite entries set to NaN, and how many were ≤ 0 or non-finite."""
    given = np.array([value is not None for value in values], dtype=bool)
    array = np.array([np.nan if value is None else value for value in values], dtype=np.float64)
    usable = given & np.isfinite(array) & (array > 0)
    return np.where(usable, array, np.nan), int(np.count_nonzero(given & ~usable))


def _note(axes: Axes, text: str) -> None:
    axes.text(0.99, 0.97, text, transform=axes.transAxes, ha="right", va="top", fontsize="small", color="0.35")


def convergence_figure(
    result_or_history: DesignResult | Sequence[IterationRecord],
    lower_bound: float | None = None,
    *,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
) -> Figure:
    """Two log-scale panels over the iterations k of Algorithm 1: J_k − 2N·n_x and ‖Q_k P_k − I‖.

    Parameters
    ----------
    result_or_history : DesignResult or sequence of IterationRecord
        Only rows of CCL steps (``program`` "ccl") have an objective J_k; the start
        and other programs are absent from the first panel. A history of one row is
        one point per panel.
    lower_bound : float, optional
        2N·n_x, the bound J_k approaches (Lemma 1); taken from the result when omitted.

    Raises
    ------
    PlotError
        For an empty history, a missing ``lower_bound`` when there are objectives, or a
        size out of range.
    """
    if isinstance(result_or_history, DesignResult):
        history = list(result_or_history.history)
        if lower_bound is None:
            lower_bound = result_or_history.objective_lower_bound
    else:
        history = list(result_or_history)
    if not history:
        raise PlotError("the history is empty: the design ended before Algorithm 1 produced a start point")
    objectives = [record.objective if record.program == "ccl" else None for record in history]
    has_objectives = any(objective is not None for objective in objectives)
    if has_objectives and lower_bound is None:
        raise PlotError("lower_bound (2N·n_x) is needed to plot J_k − 2N·n_x")

    figure = _figure(width, height, dpi)
    objective_axes, gap_axes = figure.subplots(2, 1, sharex=True)
    k = [record.index for record in history]

    excess = [None if objective is None else objective - lower_bound for objective in objectives]
    values, left_out = _positive(excess)
    objective_axes.plot(k, values, marker="o", markersize=3, color="C0")
    objective_axes.set_ylabel(r"$J_k - 2Nn_x$")
    if not has_objectives:
        _note(objective_axes, "only the start k = 0 is recorded; J_k exists from k = 1 on")
    elif left_out:
        _note(objective_axes, f"{left_out} value(s) ≤ 0 (at the bound within solver accuracy) not shown")

    values, left_out = _positive([record.complementarity_gap for record in history])
    gap_axes.plot(k, values, marker="o", markersize=3, color="C1")
    gap_axes.set_ylabel(r"$\|Q_k P_k - I\|$")
    gap_axes.set_xlabel("iteration k")
    if left_out:
        _note(gap_axes, f"{left_out} value(s) ≤ 0 not shown (0: P = Q⁻¹ exactly)")

    for axes in (objective_axes, gap_axes):
        # A log axis needs a positive value to place its ticks; a panel without one stays blank with its note.
        if any(np.any(np.isfinite(line.get_ydata())) for line in axes.get_lines()):
            axes.set_yscale("log")
        else:
            axes.set_yticks([])
        axes.grid(True, which="major", alpha=0.3)
    gap_axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(history) == 1:  # otherwise the axis spans ±0.05 around the one point, in fractional ticks
        gap_axes.set_xlim(k[0] - 0.5, k[0] + 0.5)
        gap_axes.set_xticks(k)
    objective_axes.set_title("Convergence of Algorithm 1")
    return figure


def error_figure(
    simulation: SimulationResult,
    *,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
    title: str | None = None,
) -> Figure:
    """The error norm ‖x(t) − x̂_i(t)‖ of every node over t = 0..T on a log scale, one line per node.

    Each line is labelled with its node id, in the order of ``simulation.node_ids``
    (like the paper's Fig. 3, "Norm of estimation errors at each node").
    """
    norms = simulation.error_norms
    n_nodes = len(simulation.node_ids)
    figure = _figure(width, height, dpi)
    axes = figure.subplots()
    steps = np.arange(norms.shape[0])
    if n_nodes > len(matplotlib.rcParams["axes.prop_cycle"]):
        colors = list(matplotlib.colormaps["viridis"](np.linspace(0, 1, n_nodes)))
    else:
        colors = [f"C{i}" for i in range(n_nodes)]
    left_out = 0
    for i, node_id in enumerate(simulation.node_ids):
        values, dropped = _positive(norms[:, i].tolist())
        left_out += dropped
        axes.plot(steps, values, label=node_id, color=colors[i], marker="o" if len(steps) <= 2 else None)
    axes.set_yscale("log")
    axes.set_xlabel("step t")
    axes.set_ylabel(r"$\|x(t) - \hat{x}_i(t)\|$")
    axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes.grid(True, which="major", alpha=0.3)
    heading = title or "Estimation error at each node"
    if n_nodes <= MAX_LEGEND_ENTRIES:
        axes.legend(title="node", fontsize="small")
    else:
        heading += f" ({n_nodes} nodes)"
    axes.set_title(heading)
    if left_out:
        _note(axes, f"{left_out} value(s) equal to 0 or not finite not shown")
    return figure


def _svg_in_pixels(svg: bytes, width: int, height: int) -> bytes:
    """Set the root element's width and height (matplotlib writes points) to the requested pixels."""
    text = svg.decode("utf-8")
    start = text.index("<svg")
    end = text.index(">", start)
    tag = re.sub(r'\bwidth="[^"]*"', f'width="{width}px"', text[start:end], count=1)
    tag = re.sub(r'\bheight="[^"]*"', f'height="{height}px"', tag, count=1)
    return (text[:start] + tag + text[end:]).encode("utf-8")


def render(figure: Figure, format: PlotFormat = "png") -> bytes:
    """The figure as PNG or SVG bytes, at the figure's own size and dpi."""
    _check_format(format)
    buffer = io.BytesIO()
    figure.savefig(buffer, format=format, dpi=figure.dpi)
    data = buffer.getvalue()
    if format == "svg":
        width, height = (round(size * figure.dpi) for size in figure.get_size_inches())
        data = _svg_in_pixels(data, width, height)
    return data


def convergence_plot(
    result_or_history: DesignResult | Sequence[IterationRecord],
    lower_bound: float | None = None,
    *,
    format: PlotFormat = "png",
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
) -> bytes:
    """:func:`convergence_figure` rendered as PNG or SVG bytes."""
    _check_format(format)
    return render(convergence_figure(result_or_history, lower_bound, width=width, height=height, dpi=dpi), format)


def error_plot(
    simulation: SimulationResult,
    *,
    format: PlotFormat = "png",
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
    title: str | None = None,
) -> bytes:
    """:func:`error_figure` rendered as PNG or SVG bytes."""
    _check_format(format)
    return render(error_figure(simulation, width=width, height=height, dpi=dpi, title=title), format)


def comparison_figure(
    comparison: ComparisonResult,
    *,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
    title: str | None = None,
) -> Figure:
    """RMSE over t of every estimator on a log scale: its worst node, shaded between the 5th and 95th percentiles.

    The worst node is the one with the largest steady-state MSE. Estimators that
    diverged or do not apply have no line; a note on the axes names them.
    """
    figure = _figure(width, height, dpi)
    axes = figure.subplots()
    absent = []
    drawn = 0
    for name, result in comparison.estimators.items():
        if result.status != "ok":
            absent.append(f"{name}: {result.status.replace('_', ' ')}")
            continue
        node = max(result.steady_state_mse, key=lambda key: result.steady_state_mse[key])
        color = f"C{drawn % 10}"
        drawn += 1
        rmse, _ = _positive(result.rmse[node])
        steps = np.arange(rmse.size)
        axes.plot(steps, rmse, color=color, label=f"{name} (node {node})")
        if result.rmse_p05 is not None and result.rmse_p95 is not None:
            low, _ = _positive(result.rmse_p05[node])
            high, _ = _positive(result.rmse_p95[node])
            axes.fill_between(steps, low, high, color=color, alpha=0.2, linewidth=0)
    axes.set_yscale("log")
    axes.set_xlabel("step t")
    axes.set_ylabel(r"RMSE of $x(t) - \hat{x}_i(t)$, worst node")
    axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes.grid(True, which="major", alpha=0.3)
    if drawn:
        axes.legend(fontsize="small")
    axes.set_title(title or "Estimators on the same noise: RMSE (band: 5th–95th percentile over runs)")
    if absent:
        _note(axes, "; ".join(absent))
    return figure


def comparison_plot(
    comparison: ComparisonResult,
    *,
    format: PlotFormat = "png",
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
    title: str | None = None,
) -> bytes:
    """:func:`comparison_figure` rendered as PNG or SVG bytes."""
    _check_format(format)
    return render(comparison_figure(comparison, width=width, height=height, dpi=dpi, title=title), format)


MAX_RANKING_BARS = 40  # more candidates than this: the best ones are shown, a note gives the count


def ranking_figure(
    study: object,
    *,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
) -> Figure:
    """A bar per candidate of a study, best at the top: what it is ranked by.

    ρ(S) for objective fastest, the total MSE for min_variance, the information floor for feasible
    (a logarithmic axis; without noise there is none, and the bars show each feasibility design's
    ρ(S), which the ranking does not use). ``study`` is a :class:`dse_engine.studies.study.StudyDocument`
    or its JSON form (a dict), with ``results`` ranked. Candidates with verified gains are green; the
    others grey, with their outcome written when they have no figure. The base problem's figure is a
    dashed line.
    """
    from dse_engine.studies.wording import label

    document = study.model_dump(mode="json") if hasattr(study, "model_dump") else dict(study)  # type: ignore[attr-defined]
    results = list(document.get("results") or [])
    objective = document.get("objective")

    def floor_of(result: dict) -> float | None:
        return (result.get("floors") or {}).get("information_floor")

    def figure_of(result: dict) -> float | None:
        return result.get("mse" if objective == "min_variance" else "spectral_radius")

    floored = objective == "feasible" and any(floor_of(r) is not None for r in results)
    value_of = floor_of if floored else figure_of
    if floored:
        name = "information floor (total over nodes)"
    elif objective == "min_variance":
        name = "total steady-state MSE"
    else:
        name = r"$\rho(S)$" + (" (not what feasible ranks by)" if objective == "feasible" else "")
    shown = results[:MAX_RANKING_BARS]
    figure = _figure(width, height, dpi)
    axes = figure.subplots()
    if not shown:
        _note(axes, "no candidate has finished yet")
        axes.set_title("Study ranking")
        return figure
    values = [value_of(r) for r in shown]
    positions = np.arange(len(shown))[::-1]  # the best at the top
    colors = ["C2" if r["outcome"] == "feasible" else "0.6" for r in shown]
    finite = [v for v in values if v is not None]
    base = document.get("base") or {}
    base_value = value_of(base) if base else None
    reference = [*finite, *([base_value] if base_value is not None else [])]
    right = max(reference, default=1.0) * 1.15 or 1.0
    # floors span decades (G_a's candidates 10⁵ to 10⁹): a logarithmic axis, bars from its left end
    left = min(reference, default=1.0) / 2 if floored else 0.0
    widths = [0.0 if v is None else v - left for v in values]
    axes.barh(positions, widths, left=left, color=colors)
    for y, r, v in zip(positions, shown, values, strict=True):
        if v is None:
            axes.text(left + (right - left) * 0.01, y, r["outcome"], va="center", fontsize="x-small", color="0.3")
    if base_value is not None:
        axes.axvline(base_value, color="C0", linestyle="--", label=f"base ({base['outcome']})")
        axes.legend(fontsize="small", loc="lower right")
    if not floored and objective != "min_variance" and right > 1:
        axes.axvline(1.0, color="C3", linewidth=0.8)  # ρ(S) = 1: stability
    if floored:
        axes.set_xscale("log")
        right *= 2
    axes.set_xlim(left, right)
    size = "small" if len(shown) <= 15 else "x-small" if len(shown) <= 30 else 5
    axes.set_yticks(positions, [label(r["change"]) for r in shown], fontsize=size)
    axes.set_xlabel(name)
    axes.grid(True, axis="x", alpha=0.3)
    axes.set_title(f"Study ranking, objective {document.get('objective', 'feasible')}")
    if len(results) > len(shown):
        _note(axes, f"the best {len(shown)} of {len(results)} candidates shown")
    return figure


def ranking_plot(
    study: object,
    *,
    format: PlotFormat = "png",
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
) -> bytes:
    """:func:`ranking_figure` rendered as PNG or SVG bytes."""
    _check_format(format)
    return render(ranking_figure(study, width=width, height=height, dpi=dpi), format)
