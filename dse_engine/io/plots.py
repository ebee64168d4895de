"""Pictures of a design: its history, program by program, and the estimation errors (the paper's Fig. 3).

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
from dse_engine.checks.critical_curve import CriticalCurve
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
from dse_engine.model.matrices import Matrix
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


def _time_axis(axes: Axes, steps: int, sample_period: float | None) -> np.ndarray:
    """The abscissae of t = 0..``steps`` and their label: steps, or seconds k·h for a sampled continuous-time plant."""
    k = np.arange(steps + 1)
    if sample_period is None:
        axes.set_xlabel("step t")
        axes.xaxis.set_major_locator(MaxNLocator(integer=True))
        return k
    axes.set_xlabel(f"time t = k·h [s] (h = {sample_period:g} s)")
    return k * sample_period


# The comparison plot's shaded band, named on every comparison plot (the command line's and the service's).
COMPARISON_BAND = "band: 5th–95th percentile over runs"


# What the objective of a history row is, by program (dse_engine.synthesis.ladder.Program's values).
_RATE_PROGRAMS = ("continuation", "rate_descent", "bisection", "bisection_retry")  # the λ each asked, ρ(S) ≤ λ
_EXACT_MSE_PROGRAMS = ("blue_start", "min_variance_descent")  # the exact steady-state MSE of the row's gains
_NO_OBJECTIVE = ("lmi_start", "polish")  # a feasibility LMI; the polish's figure is its ρ(S), in the top panel
FLAT = 1e-12  # a panel whose values span less than this × their scale shows one value: the rest is rounding


def _objective_kind(program: str) -> str | None:
    if program in _NO_OBJECTIVE:
        return None
    if program == "ccl":
        return r"$J_k - 2Nn_x$ (CCL)"
    if program in _RATE_PROGRAMS:
        return "λ asked (rate programs)"
    if program in _EXACT_MSE_PROGRAMS:
        return "exact MSE"
    return "SDP value"


def _programs(history: Sequence[IterationRecord]) -> list[str]:
    """The programs of the history, in the order they first ran."""
    return list(dict.fromkeys(record.program for record in history))


def _scale_axis(axes: Axes, values: Sequence[np.ndarray], scale: float | None = None) -> None:
    """A log scale for the finite values of the lines; one tick where they are equal within rounding.

    ``scale`` is the size the values are measured against (1 for ‖QP − I‖, whose rounding is about 10⁻¹⁶);
    by default the largest value.
    """
    finite = np.concatenate([np.asarray(v, dtype=np.float64) for v in values])
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:  # a log axis needs a positive value to place its ticks: blank, with its note
        axes.set_yticks([])
        return
    low, high = float(finite.min()), float(finite.max())
    size = max(abs(low), abs(high)) if scale is None else max(scale, abs(low), abs(high))
    if high - low <= FLAT * size:
        middle = 0.5 * (low + high)
        spread = abs(middle) if middle else 1.0
        axes.set_ylim(middle - spread, middle + spread)
        axes.set_yticks([middle], [f"{middle:.6g}"])
        if finite.size > 1:
            _note(axes, f"constant within rounding: {middle:.6g}")
        return
    axes.set_yscale("log")


def convergence_figure(
    result_or_history: DesignResult | Sequence[IterationRecord],
    lower_bound: float | None = None,
    *,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
) -> Figure:
    """What each program of a design did, row by row of its history, under its own name.

    Panels, over the row index k (log scales):

    - ρ(S_k) of each row's gains, where recorded;
    - each row's objective, one line per kind: J_k − 2N·n_x for Algorithm 1's CCL steps,
      the λ asked for the rate programs (ρ(S) ≤ λ where solved), the exact MSE
      for the blue start and the variance descent, the SDP's value for the others;
      none for the paper's feasibility LMI and the polish (its figure is its ρ(S));
    - ‖Q_k P_k − I‖ of Algorithm 1's rows (its start and the CCL steps), only when the
      history has CCL steps.

    The title names the programs in the order they ran ("Convergence of Algorithm 1"
    when it has nothing but Algorithm 1). A panel whose values are equal within
    rounding shows one tick and says so, never rounding noise as a curve.

    Parameters
    ----------
    result_or_history : DesignResult or sequence of IterationRecord
    lower_bound : float, optional
        2N·n_x, the bound J_k approaches (Lemma 1); taken from the result when omitted.

    Raises
    ------
    PlotError
        For an empty history, a missing ``lower_bound`` when there are CCL steps, or a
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
    ccl = [i for i, record in enumerate(history) if record.program == "ccl"]
    if ccl and lower_bound is None:
        raise PlotError("lower_bound (2N·n_x) is needed to plot J_k − 2N·n_x")

    figure = _figure(width, height, dpi)
    panels = figure.subplots(3 if ccl else 2, 1, sharex=True, squeeze=False)[:, 0]
    rate_axes, objective_axes = panels[0], panels[1]
    k = [record.index for record in history]

    rho, left_out = _positive([record.spectral_radius for record in history])
    rate_axes.plot(k, rho, marker="o", markersize=3, color="C2")
    rate_axes.set_ylabel(r"$\rho(S_k)$")
    _scale_axis(rate_axes, [rho])
    if left_out:
        _note(rate_axes, f"{left_out} value(s) ≤ 0 not shown")

    kinds: dict[str, list[float | None]] = {}
    for i, record in enumerate(history):
        kind = _objective_kind(record.program)
        if kind is None or record.objective is None:
            continue
        value = (
            record.objective - lower_bound if record.program == "ccl" and lower_bound is not None else record.objective
        )
        kinds.setdefault(kind, [None] * len(history))[i] = value
    drawn, left_out = [], 0
    for n, (kind, values) in enumerate(kinds.items()):
        shown, dropped = _positive(values)
        left_out += dropped
        programs = _programs([record for record, value in zip(history, values, strict=True) if value is not None])
        objective_axes.plot(k, shown, marker="o", markersize=3, color=f"C{n}", label=f"{kind}: {', '.join(programs)}")
        drawn.append(shown)
    objective_axes.set_ylabel("objective")
    _scale_axis(objective_axes, drawn or [np.array([np.nan])])
    if drawn:
        objective_axes.legend(fontsize="small")
    else:
        _note(objective_axes, "no row has an objective (a feasibility LMI, a polish)")
    if left_out:
        _note(objective_axes, f"{left_out} value(s) ≤ 0 (at the bound within solver accuracy) not shown")

    if ccl:
        gap_axes = panels[2]
        rows = set(ccl) | {max(ccl[0] - 1, 0)}  # the CCL steps and the start they iterate from
        gaps = [record.complementarity_gap if i in rows else None for i, record in enumerate(history)]
        values, left_out = _positive(gaps)
        gap_axes.plot(k, values, marker="o", markersize=3, color="C1")
        gap_axes.set_ylabel(r"$\|Q_k P_k - I\|$")
        _scale_axis(gap_axes, [values], scale=1.0)
        if left_out:
            _note(gap_axes, f"{left_out} value(s) ≤ 0 not shown (0: P = Q⁻¹ exactly)")

    bottom = panels[-1]
    for axes in panels:
        axes.grid(True, which="major", alpha=0.3)
    bottom.set_xlabel("iteration k" if ccl else "history row k")
    bottom.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(history) == 1:  # otherwise the axis spans ±0.05 around the one point, in fractional ticks
        bottom.set_xlim(k[0] - 0.5, k[0] + 0.5)
        bottom.set_xticks(k)
    programs = _programs(history)
    others = [program for program in programs if program != "ccl"]
    if ccl and (not others or others == programs[:1]):  # Algorithm 1 alone, after its start
        title = "Convergence of Algorithm 1" + (f" (start: {others[0].replace('_', ' ')})" if others else "")
    else:
        title = "Design history: " + ", ".join(program.replace("_", " ") for program in programs)
    rate_axes.set_title(title)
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
    (like the paper's Fig. 3, "Norm of estimation errors at each node"). For a sampled
    continuous-time plant the time axis is in seconds, t = k·h.
    """
    norms = simulation.error_norms
    n_nodes = len(simulation.node_ids)
    figure = _figure(width, height, dpi)
    axes = figure.subplots()
    times = _time_axis(axes, norms.shape[0] - 1, simulation.sample_period)
    if n_nodes > len(matplotlib.rcParams["axes.prop_cycle"]):
        colors = list(matplotlib.colormaps["viridis"](np.linspace(0, 1, n_nodes)))
    else:
        colors = [f"C{i}" for i in range(n_nodes)]
    left_out = 0
    for i, node_id in enumerate(simulation.node_ids):
        values, dropped = _positive(norms[:, i].tolist())
        left_out += dropped
        axes.plot(times, values, label=node_id, color=colors[i], marker="o" if len(times) <= 2 else None)
    axes.set_yscale("log")
    axes.set_ylabel(r"$\|x(t) - \hat{x}_i(t)\|$")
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
    diverged or do not apply have no line; a note on the axes names them. The title,
    ``title`` or a default, ends with what the band is (:data:`COMPARISON_BAND`); the
    time axis is in seconds for a continuous-time plant.
    """
    figure = _figure(width, height, dpi)
    axes = figure.subplots()
    absent = []
    drawn, banded = 0, False
    times = _time_axis(axes, comparison.steps, comparison.sample_period)
    for name, result in comparison.estimators.items():
        if result.status != "ok":
            absent.append(f"{name}: {result.status.replace('_', ' ')}")
            continue
        node = max(result.steady_state_mse, key=lambda key: result.steady_state_mse[key])
        color = f"C{drawn % 10}"
        drawn += 1
        rmse, _ = _positive(result.rmse[node])
        axes.plot(times[: rmse.size], rmse, color=color, label=f"{name} (node {node})")
        if result.rmse_p05 is not None and result.rmse_p95 is not None:
            low, _ = _positive(result.rmse_p05[node])
            high, _ = _positive(result.rmse_p95[node])
            axes.fill_between(times[: low.size], low, high, color=color, alpha=0.2, linewidth=0)
            banded = True
    axes.set_yscale("log")
    axes.set_ylabel(r"RMSE of $x(t) - \hat{x}_i(t)$, worst node")
    axes.grid(True, which="major", alpha=0.3)
    if drawn:
        axes.legend(fontsize="small")
    heading = title or "Estimators on the same noise: RMSE"
    axes.set_title(f"{heading} ({COMPARISON_BAND})" if banded else heading)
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
RANKING_LABEL_POINTS = 8.0  # the candidates' labels, in points at the rendered dpi
_RANKING_ROW_POINTS = 1.6 * RANKING_LABEL_POINTS  # the height of a bar's row: its label and some space
_RANKING_FRAME_INCHES = 1.6  # the title, the legend above the bars, the x axis and its label


def ranking_height(candidates: int, height: int, dpi: float) -> int:
    """The height in pixels of a ranking of ``candidates`` bars: ``height`` or more, so that each bar's row
    holds an 8-point label (up to the largest picture allowed)."""
    rows = min(candidates, MAX_RANKING_BARS)
    needed = (rows * _RANKING_ROW_POINTS / 72 + _RANKING_FRAME_INCHES) * dpi
    return int(min(max(height, np.ceil(needed)), PIXEL_RANGE[1]))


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
    dashed line, named in a legend above the bars. The figure is ``height`` pixels tall or taller, as
    :func:`ranking_height` says, so that every label is 8 points at ``dpi``.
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
    figure = _figure(width, ranking_height(len(shown), height, dpi), dpi)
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
        # above the bars, right-aligned, so that it covers none of them; the title is on the left
        axes.legend(fontsize="small", loc="lower right", bbox_to_anchor=(1.0, 1.0), borderaxespad=0.2, frameon=False)
    if not floored and objective != "min_variance" and right > 1:
        axes.axvline(1.0, color="C3", linewidth=0.8)  # ρ(S) = 1: stability
    if floored:
        axes.set_xscale("log")
        right *= 2
    axes.set_xlim(left, right)
    axes.set_yticks(positions, [label(r["change"]) for r in shown], fontsize=RANKING_LABEL_POINTS)
    axes.set_ylim(positions[-1] - 0.6, positions[0] + 0.6)
    axes.set_xlabel(name)
    axes.grid(True, axis="x", alpha=0.3)
    axes.set_title(f"Study ranking, objective {document.get('objective', 'feasible')}", loc="left")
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


def critical_curve_figure(
    curve: CriticalCurve,
    grid: Matrix | None = None,
    grid_fail: Sequence[float] | None = None,
    *,
    width: int = DEFAULT_WIDTH,
    height: int = DEFAULT_HEIGHT,
    dpi: float = DEFAULT_DPI,
    title: str | None = None,
) -> Figure:
    """The mean-square stability boundary of bursty loss (:mod:`dse_engine.checks.critical_curve`): the critical
    p_fail over p_recover on a log scale; with ``grid`` (ρ at curve.p_recover × ``grid_fail``, shaped as
    :func:`~dse_engine.checks.critical_curve.radius_grid` returns it) the ρ values behind it as colours and the
    contour ρ = 1 drawn, without it the stable region below the curve shaded."""
    figure = _figure(width, height, dpi)
    axes = figure.subplots()
    recover = np.asarray(curve.p_recover, dtype=float)
    if grid is not None and grid_fail is not None:
        shown = np.log10(np.clip(grid, 1e-3, None)).T  # rows: p_fail, columns: p_recover
        mesh = axes.pcolormesh(recover, grid_fail, shown, shading="nearest", cmap="RdYlGn_r", vmin=-1, vmax=1)
        bar = figure.colorbar(mesh, ax=axes)
        bar.set_label(r"$\log_{10} \rho$ of the second-moment map")
        axes.contour(recover, grid_fail, shown, levels=[0.0], colors="k", linewidths=1.0, linestyles="dashed")
        axes.plot([], [], color="k", linewidth=1.0, linestyle="dashed", label="ρ = 1 between the grid's points")
    critical, dropped = _positive(curve.p_fail)
    axes.set_yscale("log")
    if grid is None and np.any(np.isfinite(critical)):  # without the colours, the stable region is shaded
        floor = float(np.nanmin(critical)) / 10
        axes.fill_between(recover, np.full_like(recover, floor), critical, color="tab:green", alpha=0.15)
    axes.plot(recover, critical, color="tab:green", marker="o", label="critical p_fail (mean-square stable below)")
    axes.set_ylim(top=4.0)  # room above a = 1 for the note
    axes.set_xlabel(r"p_recover $b$ (bad → good per step; mean burst $1/b$)")
    axes.set_ylabel(r"p_fail $a$ (good → bad per step)")
    axes.grid(True, which="major", alpha=0.3)
    axes.legend(fontsize="small", loc="lower right")
    axes.set_title(title or "Mean-square stability under bursty loss")
    if dropped:
        _note(axes, f"{dropped} p_recover value(s) with no stable p_fail > 0 not shown")
    return figure
