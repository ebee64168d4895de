"""The paper's assumptions, checked for one problem (section "Problem Statement").

- Assumption 1 (marginal joint detectability): (C, A) is detectable, but not once
  any single node is removed.
- Assumption 3 (minimal strong digraph): strongly connected, and no edge can be
  removed without losing that.

Beyond the assumptions, :func:`analyze` reports a *necessary* condition for any
observer of eq. (observer): every source component (a strongly connected
component that hears from no one else) must be jointly detectable. If a mode v
is invisible to all nodes of such a component, the error e_i = v at each of its
nodes is an eigenvector of S = W⊗A + LC − M̄ with eigenvalue λ, |λ| ≥ 1, whatever
the gains.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, Field

from dse_engine.checks.detectability import is_detectable, undetectable_modes
from dse_engine.model import graph
from dse_engine.model.problem import Problem


class Mode(BaseModel):
    real: float
    imag: float
    abs: float

    @classmethod
    def of(cls, value: complex) -> Mode:
        return cls(real=value.real, imag=value.imag, abs=abs(value))


class Edge(BaseModel):
    source: str
    target: str


class NodeReport(BaseModel):
    detectable: bool = Field(description="(C_i, A) is detectable: the node could estimate the state alone.")
    essential: bool = Field(description="Without this node's sensor, (C, A) is no longer detectable.")


class SourceComponentReport(BaseModel):
    nodes: list[str]
    jointly_detectable: bool
    undetectable_modes: list[Mode]


class AnalysisReport(BaseModel):
    """The analysis as JSON: what ``dse analyze`` prints and ``POST /analyses`` returns."""

    jointly_detectable: bool = Field(description="(C, A) with every node's C_i is detectable.")
    undetectable_modes: list[Mode] = Field(description="Unstable modes no node sees.")
    marginally_jointly_detectable: bool = Field(
        description="Assumption 1: jointly detectable, but not once any single node is removed."
    )
    strongly_connected: bool
    minimal_strong_digraph: bool = Field(description="Assumption 3: strongly connected with no removable edge.")
    redundant_edges: list[Edge] = Field(description="Edges whose removal keeps the graph strongly connected.")
    nodes: dict[str, NodeReport]
    source_components: list[SourceComponentReport]
    necessary_conditions_hold: bool = Field(
        description="Every source component is jointly detectable; otherwise no observer can work."
    )
    findings: list[str] = Field(description="The same in sentences, with what to change.")


def _format_modes(modes: list[complex]) -> str:
    def one(value: complex) -> str:
        if abs(value.imag) < 1e-12:
            return f"{value.real:g}"
        return f"{value.real:g}{value.imag:+g}j"

    return ", ".join(f"λ = {one(m)}" for m in modes)


def _named(items: list[str], singular: str, plural: str | None = None) -> str:
    """``node 2``; ``nodes 2 and 3``; ``nodes 1, 2 and 3``."""
    if len(items) == 1:
        return f"{singular} {items[0]}"
    listed = f"{', '.join(items[:-1])} and {items[-1]}"
    return f"{plural or singular + 's'} {listed}"


def _unstable_modes(modes: list[complex]) -> str:
    """``the unstable mode λ = 10`` or ``the unstable modes λ = 1+1j, λ = 1-1j``."""
    return f"the unstable mode{'s' if len(modes) > 1 else ''} {_format_modes(modes)}"


@dataclass(frozen=True)
class SourceComponent:
    nodes: tuple[str, ...]
    jointly_detectable: bool
    undetectable_modes: tuple[complex, ...]


@dataclass(frozen=True)
class Analysis:
    """What :func:`analyze` found; :meth:`to_dict` gives the JSON form."""

    jointly_detectable: bool
    undetectable_modes: tuple[complex, ...]
    marginally_jointly_detectable: bool
    node_detectable: dict[str, bool]
    node_essential: dict[str, bool]
    strongly_connected: bool
    minimal_strong_digraph: bool
    redundant_edges: tuple[tuple[str, str], ...]
    source_components: tuple[SourceComponent, ...]
    findings: tuple[str, ...]

    @property
    def necessary_conditions_hold(self) -> bool:
        """Every source component is jointly detectable (implies joint detectability)."""
        return all(component.jointly_detectable for component in self.source_components)

    def to_document(self) -> AnalysisReport:
        return AnalysisReport(
            jointly_detectable=self.jointly_detectable,
            undetectable_modes=[Mode.of(m) for m in self.undetectable_modes],
            marginally_jointly_detectable=self.marginally_jointly_detectable,
            strongly_connected=self.strongly_connected,
            minimal_strong_digraph=self.minimal_strong_digraph,
            redundant_edges=[Edge(source=s, target=t) for s, t in self.redundant_edges],
            nodes={
                node_id: NodeReport(detectable=self.node_detectable[node_id], essential=self.node_essential[node_id])
                for node_id in self.node_detectable
            },
            source_components=[
                SourceComponentReport(
                    nodes=list(c.nodes),
                    jointly_detectable=c.jointly_detectable,
                    undetectable_modes=[Mode.of(m) for m in c.undetectable_modes],
                )
                for c in self.source_components
            ],
            necessary_conditions_hold=self.necessary_conditions_hold,
            findings=list(self.findings),
        )

    def to_dict(self) -> dict[str, Any]:
        return self.to_document().model_dump(mode="json")


def analyze(problem: Problem, tolerance: float | None = None) -> Analysis:
    """Check the paper's assumptions and the source-component condition.

    Parameters
    ----------
    problem : Problem
    tolerance : float, optional
        Relative tolerance of the PBH rank tests; defaults to
        ``problem.options.detectability_tolerance``.
    """
    tol = problem.options.detectability_tolerance if tolerance is None else tolerance
    A, ids, N = problem.A, problem.node_ids, problem.n_nodes

    missing = undetectable_modes(A, problem.stacked_C(), tol)
    jointly = not missing
    essential = {
        ids[j]: jointly and not is_detectable(A, problem.stacked_C(i for i in range(N) if i != j), tol)
        for j in range(N)
    }
    marginal = jointly and all(essential.values())
    node_detectable = {ids[i]: is_detectable(A, problem.C[i], tol) for i in range(N)}

    strongly = graph.is_strongly_connected(N, problem.edges)
    redundant = graph.redundant_edges(N, problem.edges) if strongly else []
    components = []
    for members in graph.source_components(N, problem.edges):
        modes = undetectable_modes(A, problem.stacked_C(members), tol)
        components.append(SourceComponent(tuple(ids[i] for i in members), not modes, tuple(modes)))

    findings = _findings(jointly, missing, marginal, essential, node_detectable, strongly, redundant, components, ids)
    return Analysis(
        jointly_detectable=jointly,
        undetectable_modes=tuple(missing),
        marginally_jointly_detectable=marginal,
        node_detectable=node_detectable,
        node_essential=essential,
        strongly_connected=strongly,
        minimal_strong_digraph=strongly and not redundant,
        redundant_edges=tuple((ids[s], ids[t]) for s, t in redundant),
        source_components=tuple(components),
        findings=tuple(findings),
    )


def _findings(
    jointly: bool,
    missing: list[complex],
    marginal: bool,
    essential: dict[str, bool],
    node_detectable: dict[str, bool],
    strongly: bool,
    redundant: list[tuple[int, int]],
    components: list[SourceComponent],
    ids: tuple[str, ...],
) -> list[str]:
    """Sentences a person can act on, most decisive first."""
    findings = []
    if not jointly:
        findings.append(
            f"(C, A) is not detectable: no node measures {_unstable_modes(missing)}."
            f" No distributed observer can exist; add a sensor that sees {'it' if len(missing) == 1 else 'them'}."
        )
    for c in components:
        if jointly and not c.jointly_detectable:
            names = ", ".join(c.nodes)
            modes = list(c.undetectable_modes)
            findings.append(
                f"Source component {{{names}}} receives no estimate from outside and cannot see"
                f" {_unstable_modes(modes)}: no gains can make its error converge."
                f" Add an edge into it from a node that sees {'that mode' if len(modes) == 1 else 'those modes'},"
                " or a sensor inside it."
            )
    if jointly and not marginal:
        spare = [node_id for node_id, needed in essential.items() if not needed]
        without = _named(spare, "node") if len(spare) == 1 else f"any one of {_named(spare, 'node')}"
        findings.append(
            "Assumption 1 (marginal joint detectability: (C, A) detectable, but not without any one node)"
            f" does not hold because there is sensing to spare: (C, A) stays detectable without {without}."
            " This is no obstacle: sensing beyond the paper's minimum makes a design easier."
        )
    if jointly and marginal:
        findings.append(
            "Assumption 1 (marginal joint detectability) holds: (C, A) is detectable, but not without any"
            " one node, so every node's sensor is needed."
        )
    alone = [node_id for node_id, ok in node_detectable.items() if ok]
    if alone:
        findings.append(f"{_named(alone, 'Node')} can estimate the state alone ((C_i, A) detectable).")
    if not strongly:
        sources = [("{" + ", ".join(c.nodes) + "}") for c in components]
        findings.append(
            "The graph is not strongly connected: estimates flow only downstream of the source"
            f" {_named(sources, 'component')}."
        )
    elif redundant:
        edges = [f"{ids[s]}→{ids[t]}" for s, t in redundant]
        removable = "can be removed" if len(edges) == 1 else "can each be removed (one at a time)"
        findings.append(
            "The graph is strongly connected but not minimal (Assumption 3, a minimal strong digraph, is"
            f" exceeded): {_named(edges, 'edge')} {removable} without losing strong connectivity."
        )
    else:
        findings.append("The graph is a minimal strong digraph (Assumption 3).")
    return findings
