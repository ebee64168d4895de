"""The problem document (JSON): the contract shared by the command line and the HTTP API.

```
{"system":  {"A": [[...]], "B": [[...]]},
 "nodes":   [{"id": "1", "C": [[...]]}, ...],
 "edges":   [{"source": "1", "target": "2"}, ...],
 "options": {"max_iterations": 100, "tolerance": 1e-6, "margin": 1e-6}}
```

Pydantic checks the types; :meth:`Problem.build` checks the shapes, the graph and
the limits. Both report through :class:`ProblemError`, whose fields use the
document's own paths.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from dse_engine.errors import FieldError, ProblemError
from dse_engine.problem import DesignOptions, Limits, Problem

MatrixRows = list[list[float]]


class SystemSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    A: MatrixRows = Field(description="State matrix, n×n, as a list of rows.")
    B: MatrixRows | None = Field(None, description="Input matrix, n×m; omit for a plant without input.")


class NodeSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: str = Field(min_length=1, max_length=64, description="Node identifier, unique.")
    C: MatrixRows = Field(description="Output matrix C_i, p_i×n; [] for a relay node with no sensor.")


class EdgeSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    source: str = Field(description="Node whose estimate is sent.")
    target: str = Field(description="Node that receives it every step.")


class ProblemDocument(BaseModel):
    """The problem document as it arrives, before shape and graph checks."""

    model_config = ConfigDict(extra="forbid")
    system: SystemSpec
    nodes: list[NodeSpec]
    edges: list[EdgeSpec] = Field(default_factory=list)
    options: DesignOptions = Field(default_factory=DesignOptions)

    def to_problem(self, limits: Limits | None = None) -> Problem:
        return Problem.build(
            self.system.A,
            [node.C for node in self.nodes],
            [(edge.source, edge.target) for edge in self.edges],
            B=self.system.B,
            node_ids=[node.id for node in self.nodes],
            options=self.options,
            limits=limits,
        )


def field_path(location: tuple[str | int, ...]) -> str:
    """Render a pydantic error location as ``nodes[3].C[0][1]``."""
    path = ""
    for part in location:
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path += f".{part}" if path else str(part)
    return path or "body"


def errors_from_validation(error: ValidationError) -> list[FieldError]:
    result = []
    for item in error.errors(include_url=False):
        path = field_path(tuple(item["loc"]))
        result.append(FieldError(path, f"{path}: {item['msg']}"))
    return result


def parse_problem(data: dict[str, Any] | str | bytes, limits: Limits | None = None) -> Problem:
    """Validate a problem document (a dict or JSON text) and return the :class:`Problem`."""
    try:
        if isinstance(data, (str, bytes)):
            document = ProblemDocument.model_validate_json(data)
        else:
            document = ProblemDocument.model_validate(data)
    except ValidationError as error:
        raise ProblemError(errors_from_validation(error)) from None
    return document.to_problem(limits)


def load_problem(path: str | Path, limits: Limits | None = None) -> Problem:
    """Read and validate a problem document from a JSON file."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise ProblemError([FieldError("body", f"{path} is not valid JSON: {error}")]) from None
    return parse_problem(data, limits)


def problem_to_document(problem: Problem) -> dict[str, Any]:
    """The inverse of :func:`parse_problem`."""
    system: dict[str, Any] = {"A": problem.A.tolist()}
    if problem.n_inputs:
        system["B"] = problem.B.tolist()
    return {
        "system": system,
        "nodes": [{"id": node_id, "C": c.tolist()} for node_id, c in zip(problem.node_ids, problem.C, strict=True)],
        "edges": [{"source": problem.node_ids[s], "target": problem.node_ids[t]} for s, t in problem.edges],
        "options": problem.options.model_dump(),
    }
