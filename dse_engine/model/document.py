"""The problem document (JSON): the contract shared by the command line and the HTTP API.

```
{"system":  {"A": [[...]], "B": [[...]]},
 "nodes":   [{"id": "1", "C": [[...]]}, ...],
 "edges":   [{"source": "1", "target": "2"}, ...],
 "options": {"max_iterations": 100, "tolerance": 1e-6, "margin": 1e-6}}
```

The plant is discrete-time unless ``system.time`` is ``"continuous"``; then A and B are
those of ẋ = A x + B u and ``system.sample_period`` h says how it is sampled
(:mod:`dse_engine.model.sampling`).

The communication graph comes in exactly one of three forms (a single node needs none):
``edges`` as above (``"edges": []`` for nodes that do not communicate), ``graph`` (networkx node-link
JSON, ``networkx.node_link_data(G)`` of a ``DiGraph``), or ``adjacency`` (the
paper's matrix 𝒜 = [a_ij], a_ij = 1 iff node j receives from node i).
:func:`problem_to_document` always writes ``edges``.

Pydantic checks the types; :meth:`ProblemDocument.to_problem` turns ``graph`` or
``adjacency`` into edges and :meth:`Problem.build` checks the shapes, the graph and
the limits. Both report through :class:`ProblemError`, whose fields use the
document's own paths (``graph.links[1].target``, ``adjacency[2][3]``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidatorFunctionWrapHandler,
    WithJsonSchema,
    model_validator,
)
from pydantic_core import PydanticCustomError

from dse_engine.errors import FieldError, ProblemError, field_path
from dse_engine.model.document_checks import GRAPH_FORMS, explained, missing_graph, with_raw_errors
from dse_engine.model.limits import ProblemLimits
from dse_engine.model.matrices import count
from dse_engine.model.options import Integer, Number
from dse_engine.model.problem import DesignOptions, Problem, Time

MatrixRows = list[list[Number]]
MAX_ENTRY_ERRORS = 10  # adjacency entries that are not 0 or 1 reported one by one


class SystemSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    A: MatrixRows = Field(description="State matrix, n×n, as a list of rows (A_c of ẋ = A_c x + B_c u if continuous).")
    B: MatrixRows | None = Field(None, description="Input matrix, n×m; omit for a plant without input.")
    # Left out of a dump when discrete, so that a discrete document dumps (and hashes) as it always has.
    time: Time = Field(
        "discrete",
        exclude_if=lambda time: time == "discrete",
        description=(
            "discrete: x(t+1) = A x(t) + B u(t). continuous: ẋ = A x + B u, designed on its zero-order-hold"
            " discretisation e^{A h}, ∫₀ʰ e^{A s} ds B with h = sample_period; options.noise.process is then"
            " the intensity Q_c of continuous white noise (sampled by Van Loan's method) and"
            " options.noise.measurement the covariance of each sample y_i(t_k)."
        ),
    )
    sample_period: Number | None = Field(
        None,
        exclude_if=lambda period: period is None,
        description="h > 0, the sample period of a continuous-time plant; required for it, refused otherwise.",
    )


def _node_link_id(value: Any) -> str:
    """A node id as text: JSON writers (networkx among them) often write ids as integers."""
    if isinstance(value, bool) or not isinstance(value, str | int):
        raise PydanticCustomError("node_link_id", "Input should be a string or an integer")
    return str(value)


NodeLinkId = Annotated[
    str,
    BeforeValidator(_node_link_id),
    WithJsonSchema(
        {
            "anyOf": [{"type": "string"}, {"type": "integer"}],
            "description": 'A node id; compared with nodes[].id as text, so 1 matches "1".',
        }
    ),
]
MAX_ID_LENGTH = 64
NodeId = Annotated[
    str,
    BeforeValidator(_node_link_id),
    Field(min_length=1, max_length=MAX_ID_LENGTH),
    WithJsonSchema(
        {
            "anyOf": [{"type": "string", "minLength": 1, "maxLength": MAX_ID_LENGTH}, {"type": "integer"}],
            "description": 'Node identifier, unique; a number is taken as its text, so 1 is the node "1".',
        }
    ),
]


class NodeSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: NodeId
    C: MatrixRows = Field(description="Output matrix C_i, p_i×n; [] for a relay node with no sensor.")


class EdgeSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    source: NodeLinkId = Field(description="Node whose estimate is sent.")
    target: NodeLinkId = Field(description="Node that receives it every step.")


class NodeLinkNode(BaseModel):
    """One entry of graph.nodes; further attributes are allowed and ignored."""

    model_config = ConfigDict(extra="allow")
    id: NodeLinkId


class NodeLinkEdge(BaseModel):
    """One entry of graph.links (or graph.edges); further attributes are allowed and ignored."""

    model_config = ConfigDict(extra="allow")
    source: NodeLinkId = Field(description="Node whose estimate is sent.")
    target: NodeLinkId = Field(description="Node that receives it every step.")


class NodeLinkGraph(BaseModel):
    """A directed graph in networkx node-link form: networkx.node_link_data(G) of a networkx.DiGraph.

    Older networkx versions write the edge list under links, newer ones under edges;
    either is accepted, not both.
    """

    model_config = ConfigDict(extra="forbid")
    directed: bool = Field(True, description="Must be true: the communication graph is directed.")
    multigraph: bool = Field(False, description="Written by networkx; repeated edges are refused either way.")
    graph: dict[str, Any] = Field(default_factory=dict, description="Graph attributes; ignored.")
    nodes: list[NodeLinkNode] = Field(description="Every node of the problem, each once.")
    links: list[NodeLinkEdge] | None = Field(None, description="The directed edges (source → target).")
    edges: list[NodeLinkEdge] | None = Field(None, description="The same list under its newer name; give one.")


class ProblemDocument(BaseModel):
    """The problem document as it arrives, before shape and graph checks.

    The communication graph is given by exactly one of edges, graph and adjacency
    (``"edges": []`` says that the nodes do not communicate); a single node needs none.
    """

    model_config = ConfigDict(extra="forbid")
    system: SystemSpec
    nodes: list[NodeSpec]
    edges: list[EdgeSpec] = Field(
        default_factory=list,
        description=(
            "The directed communication edges; [] when the nodes do not communicate. Leave out, or empty,"
            " when graph or adjacency is given."
        ),
    )
    graph: NodeLinkGraph | None = Field(
        None,
        description=(
            "The communication graph as networkx node-link JSON (networkx.node_link_data of a DiGraph);"
            " node ids must be those of nodes, compared as text. Edges are taken in the order listed."
        ),
    )
    adjacency: list[list[Integer]] | None = Field(
        None,
        description=(
            "The communication graph as the paper's N×N adjacency matrix 𝒜 in the order of nodes:"
            " adjacency[i][j] = 1 iff node j receives node i's estimate (row = source, column ="
            " target), else 0; the diagonal is 0. Edges are taken row by row."
        ),
    )
    options: DesignOptions = Field(default_factory=DesignOptions)

    @model_validator(mode="wrap")
    @classmethod
    def _with_shape_errors(cls, data: Any, handler: ValidatorFunctionWrapHandler) -> ProblemDocument:
        """A type or option error must not hide the shape errors of the same document: when
        pydantic refuses it, the matrices are checked as well and their errors join pydantic's."""
        try:
            return handler(data)
        except ValidationError as error:
            raise with_raw_errors(error, data, cls) from None

    def given_graph_forms(self) -> list[str]:
        """Which of edges, graph and adjacency the document uses (an empty edge list counts as absent)."""
        present = {"edges": bool(self.edges), "graph": self.graph is not None, "adjacency": self.adjacency is not None}
        return [form for form in GRAPH_FORMS if present[form]]

    def to_problem(self, limits: ProblemLimits | None = None) -> Problem:
        """Check shapes, graph and limits; raises :class:`ProblemError` with every violation found."""
        limits = limits or ProblemLimits()
        ids = [node.id for node in self.nodes]
        errors: list[FieldError] = []
        forms = self.given_graph_forms()
        edges: list[tuple[str, str]] = []
        if not forms and "edges" not in self.model_fields_set:
            errors += missing_graph(len(ids))
        elif len(forms) > 1:
            errors.append(
                FieldError(
                    forms[1], f"give only one of edges, graph, adjacency; the document has {' and '.join(forms)}"
                )
            )
        elif self.graph is not None:
            edges = _graph_edges(self.graph, ids, limits, errors)
        elif self.adjacency is not None:
            edges = _adjacency_edges(self.adjacency, ids, limits, errors)
        else:
            edges = [(edge.source, edge.target) for edge in self.edges]
        try:
            problem = Problem.build(
                self.system.A,
                [node.C for node in self.nodes],
                edges,
                B=self.system.B,
                node_ids=ids,
                options=self.options,
                limits=limits,
                time=self.system.time,
                sample_period=self.system.sample_period,
            )
        except ProblemError as error:
            raise ProblemError(errors + error.errors) from None
        if errors:
            raise ProblemError(errors)
        return problem


def _graph_edges(
    graph: NodeLinkGraph, ids: list[str], limits: ProblemLimits, errors: list[FieldError]
) -> list[tuple[str, str]]:
    """The edges of a node-link graph, checked against the document's nodes with ``graph.*`` paths."""
    if not graph.directed:
        errors.append(
            FieldError(
                "graph.directed",
                "graph.directed is false, but the communication graph is directed: build a networkx.DiGraph"
                " (G.to_directed() makes every undirected edge a pair of directed ones)",
            )
        )
        return []
    known = set(ids)
    listed: dict[str, int] = {}
    for k, node in enumerate(graph.nodes):
        node_id = node.id
        path = f"graph.nodes[{k}].id"
        if node_id not in known:
            errors.append(FieldError(path, f"{path} '{node_id}' is not a node"))
        elif node_id in listed:
            errors.append(FieldError(path, f"{path} '{node_id}' repeats graph.nodes[{listed[node_id]}].id"))
        else:
            listed[node_id] = k
    for i, node_id in enumerate(ids):
        if node_id not in listed and ids.index(node_id) == i:
            errors.append(
                FieldError("graph.nodes", f"graph.nodes lacks node '{node_id}' (nodes[{i}]); list every node once")
            )

    if graph.links is not None and graph.edges is not None:
        errors.append(FieldError("graph", "graph has both links and edges; give the edge list under one of them"))
        return []
    key = "links" if graph.links is not None else "edges"
    links = graph.links if graph.links is not None else graph.edges
    if links is None:
        errors.append(FieldError("graph.links", "graph has no edge list: give graph.links (or graph.edges)"))
        return []
    if len(links) > limits.max_edges:
        errors.append(
            FieldError(f"graph.{key}", f"graph.{key} has {len(links)} entries; at most {limits.max_edges} are allowed")
        )
        return []
    result: list[tuple[str, str]] = []
    seen: dict[tuple[str, str], int] = {}
    for k, link in enumerate(links):
        path = f"graph.{key}[{k}]"
        source, target = link.source, link.target
        unknown = [(end, node_id) for end, node_id in (("source", source), ("target", target)) if node_id not in known]
        for end, node_id in unknown:
            errors.append(FieldError(f"{path}.{end}", f"{path}.{end} '{node_id}' is not a node"))
        if unknown:
            continue
        if source == target:
            errors.append(FieldError(path, f"{path} is a self-loop on '{source}'; a node always uses its own estimate"))
        elif (source, target) in seen:
            errors.append(
                FieldError(path, f"{path} repeats graph.{key}[{seen[source, target]}] ('{source}' → '{target}')")
            )
        else:
            seen[source, target] = k
            result.append((source, target))
    return result


def _adjacency_edges(
    matrix: list[list[int]], ids: list[str], limits: ProblemLimits, errors: list[FieldError]
) -> list[tuple[str, str]]:
    """The edges (i, j) with adjacency[i][j] = 1, row by row; a_ij = 1 iff node j receives from node i."""
    n_nodes = len(ids)
    if len(matrix) != n_nodes:
        errors.append(
            FieldError("adjacency", f"adjacency has {count(len(matrix), 'row')} but there are {count(n_nodes, 'node')}")
        )
        return []
    short = False
    for i, row in enumerate(matrix):
        if len(row) != n_nodes:
            errors.append(
                FieldError(
                    f"adjacency[{i}]",
                    f"adjacency[{i}] has {count(len(row), 'entry', 'entries')} but there are {count(n_nodes, 'node')}",
                )
            )
            short = True
    if short:
        return []
    not_binary = [(i, j, value) for i, row in enumerate(matrix) for j, value in enumerate(row) if value not in (0, 1)]
    for i, j, value in not_binary[:MAX_ENTRY_ERRORS]:
        errors.append(FieldError(f"adjacency[{i}][{j}]", f"adjacency[{i}][{j}] must be 0 or 1, got {value}"))
    if len(not_binary) > MAX_ENTRY_ERRORS:
        extra = len(not_binary) - MAX_ENTRY_ERRORS
        errors.append(FieldError("adjacency", f"adjacency has {count(extra, 'more entry', 'more entries')} not 0 or 1"))
    for i in range(n_nodes):
        if matrix[i][i] == 1:
            errors.append(
                FieldError(
                    f"adjacency[{i}][{i}]",
                    f"adjacency[{i}][{i}] is 1, a self-loop on '{ids[i]}'; a node always uses its own estimate,"
                    " so the diagonal must be 0",
                )
            )
    edges = [(ids[i], ids[j]) for i, row in enumerate(matrix) for j, value in enumerate(row) if value == 1 and i != j]
    if len(edges) > limits.max_edges:
        errors.append(
            FieldError("adjacency", f"adjacency has {len(edges)} edges; at most {limits.max_edges} are allowed")
        )
        return []
    return edges


def errors_from_validation(error: ValidationError, model: type[BaseModel] | None = None) -> list[FieldError]:
    """Each error of ``error`` named by its path; with ``model``, the one validated, a field it does not
    know gets the nearest one it does ("did you mean 'edges'?")."""
    result = []
    for item in error.errors(include_url=False):
        path = field_path(tuple(item["loc"]))
        message = item["msg"] if model is None else explained(item, model)
        result.append(FieldError(path, message if message.startswith(path) else f"{path}: {message}"))
    return result


def parse_problem(data: dict[str, Any] | str | bytes, limits: ProblemLimits | None = None) -> Problem:
    """Validate a problem document (a dict or JSON text) and return the :class:`Problem`."""
    try:
        if isinstance(data, (str, bytes)):
            document = ProblemDocument.model_validate_json(data)
        else:
            document = ProblemDocument.model_validate(data)
    except ValidationError as error:
        raise ProblemError(errors_from_validation(error)) from None
    return document.to_problem(limits)


def load_problem(path: str | Path, limits: ProblemLimits | None = None) -> Problem:
    """Read and validate a problem document from a JSON file."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise ProblemError([FieldError("body", f"{path} is not valid JSON: {error}")]) from None
    return parse_problem(data, limits)


def problem_to_document(problem: Problem) -> dict[str, Any]:
    """The inverse of :func:`parse_problem`: a sampled plant is written as it was given, continuous."""
    plant = problem.given_plant()
    system: dict[str, Any] = {"A": plant["A"].tolist()}
    if plant["B"] is not None:
        system["B"] = plant["B"].tolist()
    if problem.sampling is not None:
        system.update(time=problem.time, sample_period=problem.sample_period)
    return {
        "system": system,
        "nodes": [{"id": node_id, "C": c.tolist()} for node_id, c in zip(problem.node_ids, problem.C, strict=True)],
        "edges": [{"source": problem.node_ids[s], "target": problem.node_ids[t]} for s, t in problem.edges],
        "options": problem.options.model_dump(),
    }
