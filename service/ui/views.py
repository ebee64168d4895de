"""What the pages show of a design, read from its record: the figures of a list row, the problem at a glance,
the verdict in words and the per-node chart. Every figure is the stored one (the API's), never recomputed."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from service.status import Status
from service.store.records import DesignRecord
from service.ui import charts

SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")
FLOOR_MET = 1e-3  # an MSE within 0.1 % of the information floor is said to meet it


def number(value: float | None, digits: int = 6) -> str:
    """A figure as the pages print it: ``digits`` significant digits, a dash when there is none."""
    if value is None:
        return "—"
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    shown = f"{value:.{digits}g}"
    if shown == "1" and value != 1:  # a rate bound of 0.9999995 is not 1
        shown = f"{value:.10g}"
    if "e" in shown:  # 1.00203e+07 → 1.00203·10⁷
        mantissa, exponent = shown.split("e")
        shown = f"{mantissa}·10{str(int(exponent)).translate(charts.SUPERSCRIPTS)}"
    return shown


def total_mse(performance: dict[str, Any] | None) -> float | None:
    per_node = (performance or {}).get("steady_state_mse")
    return sum(per_node.values()) if per_node else None


@dataclass(frozen=True)
class Row:
    """A design as the list shows it."""

    design: DesignRecord
    objective: str
    nodes: int
    states: int
    spectral_radius: float | None
    mse: float | None

    @classmethod
    def of(cls, design: DesignRecord) -> Row:
        problem = design.problem
        return cls(
            design=design,
            objective=(problem.get("options") or {}).get("objective", "feasible"),
            nodes=len(problem.get("nodes") or []),
            states=len(problem["system"]["A"]),
            spectral_radius=(design.verification or {}).get("spectral_radius"),
            mse=total_mse(design.performance),
        )


def _sensed(rows: list[list[float]]) -> str:
    """What a node's C measures, briefly: the states its rows weigh (x₂, x₃), or "relay" for none."""
    if not rows:
        return "relay"
    states = sorted({k for row in rows for k, value in enumerate(row) if value != 0})
    if not states:
        return "zero C"
    shown = ", ".join(f"x{str(k + 1).translate(SUBSCRIPTS)}" for k in states[:4])
    return shown + ("…" if len(states) > 4 else "")


def edges_of(document: dict[str, Any]) -> list[tuple[str, str]]:
    """The edges of a stored problem document, whichever of its three forms it gives them in."""
    ids = [str(node["id"]) for node in document["nodes"]]
    if document.get("adjacency"):
        return [(ids[i], ids[j]) for i, row in enumerate(document["adjacency"]) for j, a in enumerate(row) if a]
    if document.get("graph"):
        return [(str(link["source"]), str(link["target"])) for link in document["graph"].get("links", [])]
    return [(str(edge["source"]), str(edge["target"])) for edge in document.get("edges") or []]


def graph_svg(document: dict[str, Any], highlight: charts.Highlight | None = None) -> str:
    ids = [str(node["id"]) for node in document["nodes"]]
    senses = {str(node["id"]): _sensed(node.get("C") or []) for node in document["nodes"]}
    return charts.graph_drawing(ids, edges_of(document), senses, highlight=highlight)


def glance(document: dict[str, Any]) -> list[tuple[str, str]]:
    """The problem in a few (label, value) pairs: n, N, inputs, noise, loss, objective."""
    options = document.get("options") or {}
    B = document["system"].get("B") or []
    noise = options.get("noise")
    loss = options.get("link_loss")
    return [
        ("States n", str(len(document["system"]["A"]))),
        ("Nodes N", str(len(document["nodes"]))),
        ("Edges", str(len(edges_of(document)))),
        ("Inputs m", str(len(B[0]) if B and B[0] else 0)),
        ("Noise", "given (W, V)" if noise else "none: no MSE figures"),
        ("Link loss", "none" if loss is None else f"p = {loss}" if not isinstance(loss, dict) else "per edge"),
        ("Objective", options.get("objective", "feasible")),
        ("Lyapunov matrix", options.get("lyapunov", "auto")),
    ]


def verdict(design: DesignRecord) -> tuple[str, list[str], list[str]]:
    """A headline, what is proven and what is not, in words, from the stored result."""
    verification = design.verification or {}
    certificate = design.certificate or {}
    performance = design.performance or {}
    proven: list[str] = []
    not_proven: list[str] = []
    if design.status is Status.FAILED:
        return "The design failed.", [], [f"Nothing is proven: {design.error or 'the run stopped with an error'}."]
    if design.status is Status.CANCELLED:
        return "The design was cancelled.", [], ["Nothing is proven: it was stopped before it ended."]
    if not design.has_gains:
        headline = f"No gains: {design.outcome}. {design.message or ''}".strip()
        return headline, [], ["No observer gains passed the independent check, so no decay rate is claimed."]
    rho = verification.get("spectral_radius")
    proven.append(
        f"Every node's estimation error decays: ρ(S) = {number(rho)} < 1, rebuilt from the gains and re-checked"
        " independently of the solver (Lyapunov decrease"
        f" {number(verification.get('lyapunov_decrease'), 3)})."
    )
    if certificate.get("rate_bound") is not None:
        proven.append(f"‖e(t)‖ ≤ c·λᵗ‖e(0)‖ with λ = {number(certificate['rate_bound'], 8)} (certificate).")
    if certificate.get("mse_bound") is not None:
        proven.append(f"Steady-state Σᵢ E‖eᵢ‖² ≤ {number(certificate['mse_bound'])} under the given noise.")
    elif not (design.problem.get("options") or {}).get("noise"):
        not_proven.append("No MSE bound: the problem gives no noise (options.noise).")
    margin = performance.get("loss_margin")
    if margin is not None:
        proven.append(f"Mean-square stable while each message is lost with probability up to {number(margin, 3)}.")
    else:
        not_proven.append(performance.get("loss_note") or "No loss margin was computed.")
    ratio = _floor_ratio(performance)
    if ratio is not None and ratio <= 1 + FLOOR_MET:
        proven.append(
            "The steady-state MSE is at the information floor (within 0.1 %): no estimator with this network and"
            " these sensors does better; only a change of either lowers it."
        )
    elif ratio is not None:
        not_proven.append(
            f"Optimality: the MSE is {number(ratio, 4)}× the information floor (summed over nodes); an estimator"
            " with this network may do better."
        )
    return f"Feasible: verified gains, ρ(S) = {number(rho)}.", proven, not_proven


def _floor_ratio(performance: dict[str, Any]) -> float | None:
    """Σ MSE / Σ information floor, when both are known."""
    mse, floor = performance.get("steady_state_mse") or {}, performance.get("information_floor_mse") or {}
    low = sum(floor.values())
    return sum(mse.values()) / low if low > 0 else None


def node_chart(design: DesignRecord) -> str | None:
    """Per node: the exact steady-state MSE beside the information floor and the centralised Kalman floor."""
    performance = design.performance or {}
    mse = performance.get("steady_state_mse")
    if not mse:
        return None
    nodes = list(mse)
    series = [charts.Series("exact MSE", [mse[node] for node in nodes])]
    for key, name in (("information_floor_mse", "information floor"), ("centralized_kalman_mse", "centralised floor")):
        figures = performance.get(key) or {}
        series.append(charts.Series(name, [figures.get(node) for node in nodes]))
    return charts.bar_chart("Steady-state MSE per node", nodes, series, log=None)
