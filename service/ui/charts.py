"""The dashboard's pictures as inline SVG, drawn by the server from the figures it already holds.

Three kinds: a line chart (convergence, simulated errors), a grouped bar chart (per-node MSE beside its floors,
a study's ranking) and the communication graph. Text is at least 12 px; colours come from one palette that
stays distinguishable for the common colour-vision deficiencies (Okabe–Ito).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from html import escape

import networkx as nx

PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442", "#000000")
FONT = 'font-family="system-ui, sans-serif" font-size="13"'
WIDTH, HEIGHT = 560, 280
MARGIN_LEFT, MARGIN_RIGHT, MARGIN_TOP, MARGIN_BOTTOM = 64, 16, 28, 44
LOG_SPREAD = 100
SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
PLOT_W, PLOT_H = WIDTH - MARGIN_LEFT - MARGIN_RIGHT, HEIGHT - MARGIN_TOP - MARGIN_BOTTOM


@dataclass(frozen=True)
class Series:
    name: str
    values: Sequence[float | None]  # y for x = x_start, x_start + 1, …; None or a non-finite value is a gap


def _finite(value: float | None, log: bool) -> bool:
    return value is not None and math.isfinite(value) and (value > 0 or not log)


def _ticks(low: float, high: float, count: int = 5) -> list[float]:
    """About ``count`` round values covering [low, high]."""
    if high <= low:
        return [low]
    raw = (high - low) / count
    step = 10 ** math.floor(math.log10(raw))
    step *= next(factor for factor in (1, 2, 5, 10) if factor * step >= raw)
    first = math.ceil(low / step) * step
    return [first + k * step for k in range(int((high - first) / step + 1e-9) + 1)]


def _label(value: float) -> str:
    """A tick's value: 0.25, 120, or 5·10⁻⁵ for the very small and the very large."""
    if value == 0 or 1e-3 <= abs(value) < 1e3:
        return f"{value:.3g}"
    mantissa, exponent = f"{value:.2e}".split("e")
    mantissa = mantissa.rstrip("0").rstrip(".")
    power = f"10{str(int(exponent)).translate(SUPERSCRIPTS)}"
    return power if mantissa == "1" else f"{mantissa}·{power}"


def _y_axis(low: float, high: float, log: bool) -> tuple[Callable[[float], float], list[str]]:
    """The y of a value (``low``..``high`` in scaled units: decades when ``log``) and the frame, labels and grid."""
    scale = math.log10 if log else float

    def y_of(value: float) -> float:
        return MARGIN_TOP + PLOT_H * (1 - (scale(value) - low) / (high - low))

    body = [f'<rect x="{MARGIN_LEFT}" y="{MARGIN_TOP}" width="{PLOT_W}" height="{PLOT_H}" fill="none" stroke="#999"/>']
    for tick in [10.0**e for e in range(int(low), int(high) + 1)] if log else _ticks(low, high):
        y = y_of(tick)
        body.append(f'<text x="{MARGIN_LEFT - 6}" y="{y + 4:.1f}" text-anchor="end">{_label(tick)}</text>')
        body.append(f'<line x1="{MARGIN_LEFT}" x2="{MARGIN_LEFT + PLOT_W}" y1="{y:.1f}" y2="{y:.1f}" stroke="#eee"/>')
    return y_of, body


def _frame(title: str, body: list[str], label: str, points: int) -> str:
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {WIDTH} {HEIGHT}" role="img" class="chart"'
        f' aria-label="{escape(label)}" data-points="{points}" {FONT}>'
        f'<title>{escape(title)}</title><text x="{MARGIN_LEFT}" y="18" font-weight="600">{escape(title)}</text>'
        + "".join(body)
        + "</svg>"
    )


def _legend(names: Sequence[str]) -> list[str]:
    items, x = [], MARGIN_LEFT
    for k, name in enumerate(names):
        items.append(
            f'<rect x="{x}" y="{HEIGHT - 16}" width="12" height="12" fill="{PALETTE[k % len(PALETTE)]}"/>'
            f'<text x="{x + 16}" y="{HEIGHT - 5}">{escape(name)}</text>'
        )
        x += 28 + 8 * len(name)
    return items


def line_chart(
    title: str,
    series: Sequence[Series],
    *,
    x_label: str,
    log: bool = False,
    reference: float | None = None,
    reference_label: str = "",
    x_start: int = 0,
) -> str:
    """Lines over x = x_start, x_start + 1, …; ``log``: a log-scale y axis; ``reference``: a dashed level (ρ = 1)."""
    values = [v for s in series for v in s.values if _finite(v, log)]
    if reference is not None:
        values.append(reference)
    count = max((len(s.values) for s in series), default=0)
    if not values or count == 0:
        return _frame(title, [f'<text x="{MARGIN_LEFT}" y="{HEIGHT / 2}">Nothing recorded yet.</text>'], title, 0)
    scale = math.log10 if log else float
    low, high = scale(min(values)), scale(max(values))
    if log:
        low, high = math.floor(low), math.ceil(high)
    if high - low < 1e-12:
        low, high = low - 0.5, high + 0.5
    x_span = max(count - 1, 1)
    plot_w = PLOT_W

    def x_of(k: int) -> float:
        return MARGIN_LEFT + plot_w * k / x_span

    y_of, body = _y_axis(low, high, log)
    for tick in _ticks(0, x_span, 6):
        x = x_of(int(tick))
        body.append(f'<text x="{x:.1f}" y="{HEIGHT - 26}" text-anchor="middle">{int(tick) + x_start}</text>')
    right = MARGIN_LEFT + plot_w
    body.append(f'<text x="{right}" y="{HEIGHT - 6}" text-anchor="end" font-style="italic">{escape(x_label)}</text>')
    if reference is not None:
        y = y_of(reference)
        body.append(
            f'<line x1="{MARGIN_LEFT}" x2="{MARGIN_LEFT + plot_w}" y1="{y:.1f}" y2="{y:.1f}" stroke="#555"'
            f' stroke-dasharray="5 4"/><text x="{MARGIN_LEFT + plot_w - 4}" y="{y - 5:.1f}" text-anchor="end"'
            f' fill="#555">{escape(reference_label)}</text>'
        )
    for k, line in enumerate(series):
        colour = PALETTE[k % len(PALETTE)]
        points = [f"{x_of(i):.1f},{y_of(v):.1f}" for i, v in enumerate(line.values) if _finite(v, log)]
        if len(points) == 1:
            x, y = points[0].split(",")
            body.append(f'<circle cx="{x}" cy="{y}" r="3" fill="{colour}"/>')
        elif points:
            body.append(f'<polyline fill="none" stroke="{colour}" stroke-width="2" points="{" ".join(points)}"/>')
    if len(series) > 1:
        body.extend(_legend([s.name for s in series]))
    return _frame(title, body, title, count)


def bar_chart(title: str, categories: Sequence[str], series: Sequence[Series], *, log: bool | None = False) -> str:
    """Grouped bars: for each category one bar per series (a missing value draws no bar). ``log=None``: a log
    scale when the positive values span more than :data:`LOG_SPREAD`, so that the small ones stay visible."""
    if log is None:
        positive = [v for s in series for v in s.values if _finite(v, True)]
        log = bool(positive) and max(positive) > LOG_SPREAD * min(positive)
        title += ", log scale" if log else ""
    values = [v for s in series for v in s.values if _finite(v, log)]
    if not values or not categories:
        return _frame(title, [f'<text x="{MARGIN_LEFT}" y="{HEIGHT / 2}">No figures to show.</text>'], title, 0)
    scale = math.log10 if log else float
    high = scale(max(values))
    low = math.floor(scale(min(values)) - 0.3) if log else 0.0  # the smallest bar keeps some height
    if log:
        high = math.ceil(high)
    if high - low < 1e-12:
        high = low + 1
    group = PLOT_W / len(categories)
    bar = group * 0.8 / max(len(series), 1)
    y_of, body = _y_axis(low, high, log)
    bottom = MARGIN_TOP + PLOT_H
    for c, category in enumerate(categories):
        left = MARGIN_LEFT + c * group + group * 0.1
        for k, line in enumerate(series):
            value = line.values[c] if c < len(line.values) else None
            if not _finite(value, log):
                continue
            top = y_of(value)  # type: ignore[arg-type]
            body.append(
                f'<rect x="{left + k * bar:.1f}" y="{top:.1f}" width="{bar * 0.92:.1f}" height="{bottom - top:.1f}"'
                f' fill="{PALETTE[k % len(PALETTE)]}"><title>{escape(line.name)} {escape(category)}:'
                f" {value:.4g}</title></rect>"
            )
        body.append(
            f'<text x="{MARGIN_LEFT + (c + 0.5) * group:.1f}" y="{bottom + 16}" text-anchor="middle">'
            f"{escape(category)}</text>"
        )
    body.extend(_legend([s.name for s in series]))
    return _frame(title, body, title, len(categories))


@dataclass(frozen=True)
class Highlight:
    """A change to draw on the graph: an edge to add or remove, or a node whose sensor changes."""

    kind: str  # add_edge, remove_edge, add_sensor, remove_sensor
    source: str | None = None
    target: str | None = None
    node: str | None = None


def graph_drawing(
    nodes: Sequence[str],
    edges: Sequence[tuple[str, str]],
    senses: dict[str, str],
    *,
    highlight: Highlight | None = None,
    width: int = 560,
    height: int = 340,
) -> str:
    """The communication graph: a node per sensor with what it senses under its name, an arrow per edge
    (source sends to target); a recommended change drawn in orange (dashed when it removes)."""
    graph = nx.DiGraph()
    graph.add_nodes_from(nodes)
    graph.add_edges_from(edges)
    if highlight is not None and highlight.kind == "add_edge" and highlight.source and highlight.target:
        graph.add_edge(highlight.source, highlight.target)
    layout = nx.circular_layout(graph) if len(nodes) <= 12 else nx.spring_layout(graph, seed=0)
    pad = 56

    def at(node: str) -> tuple[float, float]:
        x, y = layout[node]
        return pad + (x + 1) / 2 * (width - 2 * pad), pad / 2 + (y + 1) / 2 * (height - 2 * pad)

    radius = 16 if len(nodes) <= 30 else 8
    body = [
        '<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7"'
        ' orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="#555"/></marker>'
        '<marker id="arrow-change" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7"'
        ' orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="#D55E00"/></marker></defs>'
    ]
    for source, target in graph.edges:
        changed = (
            highlight is not None
            and highlight.kind in ("add_edge", "remove_edge")
            and (source, target) == (highlight.source, highlight.target)
        )
        (x1, y1), (x2, y2) = at(source), at(target)
        length = math.hypot(x2 - x1, y2 - y1) or 1.0
        dx, dy = (x2 - x1) / length, (y2 - y1) / length
        bend = 0.0 if not graph.has_edge(target, source) else 4.0  # two-way edges side by side
        ox, oy = -dy * bend, dx * bend
        if changed:
            dashed = ' stroke-dasharray="6 4"' if highlight is not None and highlight.kind == "remove_edge" else ""
            style = (
                f'stroke="#D55E00" stroke-width="3" marker-end="url(#arrow-change)"{dashed}'
                f' class="change" data-edge="{escape(source)}→{escape(target)}"'
            )
        else:
            style = 'stroke="#555" stroke-width="1.5" marker-end="url(#arrow)"'
        body.append(
            f'<line x1="{x1 + dx * radius + ox:.1f}" y1="{y1 + dy * radius + oy:.1f}"'
            f' x2="{x2 - dx * (radius + 2) + ox:.1f}" y2="{y2 - dy * (radius + 2) + oy:.1f}" {style}>'
            f"<title>{escape(source)} sends to {escape(target)}</title></line>"
        )
    for node in nodes:
        x, y = at(node)
        changed = highlight is not None and highlight.node == node
        fill = "#FBE3D1" if changed else "#E8F1FA"
        stroke = "#D55E00" if changed else "#0072B2"
        extra = f' class="change" data-node="{escape(node)}"' if changed else ""
        body.append(
            f'<g{extra}><circle cx="{x:.1f}" cy="{y:.1f}" r="{radius}" fill="{fill}" stroke="{stroke}"'
            f' stroke-width="2"/><text x="{x:.1f}" y="{y + 4.5:.1f}" text-anchor="middle" font-weight="600">'
            f"{escape(node)}</text>"
        )
        if radius >= 16 and senses.get(node):  # outwards from the centre, away from the edges
            away = math.hypot(x - width / 2, y - height / 2) or 1.0
            ux, uy = (x - width / 2) / away, (y - height / 2) / away
            lx, ly = x + ux * (radius + 6), y + uy * (radius + 12) + 4
            anchor = "start" if ux > 0.4 else "end" if ux < -0.4 else "middle"
            label = escape(senses[node])
            body.append(f'<text x="{lx:.1f}" y="{ly:.1f}" text-anchor="{anchor}" fill="#333">{label}</text>')
        body.append("</g>")
    label = f"Communication graph: {len(nodes)} nodes, {len(graph.edges)} edges"
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" role="img" class="graph"'
        f' aria-label="{label}" {FONT}><title>{label}</title>' + "".join(body) + "</svg>"
    )
