"""The checks of a raw problem document that pydantic refused: so that a type or option error
does not hide the shape and edge errors of the same document, Problem.build is run on what
can be read of it (entries pydantic refused as numbers read as 0; pydantic names those), and
its errors join pydantic's in one ValidationError. A field that is not one of the document's
gets the nearest known name ("did you mean 'edges'?")."""

from __future__ import annotations

import difflib
import re
from typing import Any, get_args

from pydantic import BaseModel, TypeAdapter, ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

from dse_engine.errors import FieldError, ProblemError, field_path
from dse_engine.model.limits import ProblemLimits
from dse_engine.model.options import Number
from dse_engine.model.problem import Problem

_NUMBER = TypeAdapter(Number)
GRAPH_FORMS = ("edges", "graph", "adjacency")
EXTRA = "extra_forbidden"


def missing_graph(n_nodes: int) -> list[FieldError]:
    """The error of a document of ``n_nodes`` that gives none of edges, graph and adjacency: [] for one
    node, which has nobody to communicate with."""
    if n_nodes < 2:
        return []
    return [
        FieldError(
            "edges",
            f"the document has {n_nodes} nodes but no communication graph: give one of edges, graph and"
            ' adjacency ("edges": [] when the nodes do not communicate)',
        )
    ]


def with_raw_errors(error: ValidationError, data: Any, model: type[BaseModel]) -> ValidationError:
    """``error`` with the errors Problem.build finds in ``data`` added (those pydantic has not named), and
    each field ``model`` does not know named with the nearest field it does."""
    items = error.errors()
    named = {field_path(tuple(item["loc"])) for item in items}
    found = [item for item in raw_errors(data) if item.field not in named]
    if not found and not any(item["type"] == EXTRA for item in items):
        return error
    details = [_detail(tuple(item["loc"]), explained(item, model), item["input"], item["type"]) for item in items]
    details += [_detail(_location(item.field), item.message, None, "problem_shape") for item in found]
    return ValidationError.from_exception_data(error.title, details)


def explained(item: Any, model: type[BaseModel]) -> str:
    """pydantic's message, or for a field ``model`` does not know, the known name it is nearest to."""
    if item["type"] != EXTRA or not item["loc"]:
        return item["msg"]
    *parent, name = item["loc"]
    known = known_fields(model, tuple(parent))
    if not known:
        return item["msg"]
    by_lower_case = {field.lower(): field for field in known}  # "ID" is nearest to "id"
    nearest = difflib.get_close_matches(str(name).lower(), list(by_lower_case), n=1)
    return f"did you mean '{by_lower_case[nearest[0]]}'? {item['msg']}" if nearest else item["msg"]


def known_fields(model: type[BaseModel], location: tuple[str | int, ...]) -> list[str]:
    """The field names of the model found at ``location`` inside ``model`` (list indices skipped);
    [] where ``location`` leads to no model (a dict of ids, say)."""
    models = [model]
    for part in location:
        if isinstance(part, int):
            continue
        models = [inner for m in models if part in m.model_fields for inner in _models(m.model_fields[part].annotation)]
    return sorted({name for m in models for name in m.model_fields})


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models inside a field's annotation: ``list[NodeSpec]`` → [NodeSpec]."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [model for argument in get_args(annotation) for model in _models(argument)]


def _detail(loc: tuple[str | int, ...], message: str, value: Any, kind: str) -> InitErrorDetails:
    return {"type": PydanticCustomError(kind, message), "loc": loc, "input": value}


def _numbers_or_zero(value: Any) -> list[list[float]] | None:
    """A list of rows with every entry pydantic refuses as a number set to 0 (pydantic names those
    entries); None when ``value`` is not a list of rows at all."""
    if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
        return None
    rows = []
    for row in value:
        entries = []
        for entry in row:
            try:
                entries.append(_NUMBER.validate_python(entry))
            except ValidationError:
                entries.append(0.0)
        rows.append(entries)
    return rows


def raw_errors(data: Any) -> list[FieldError]:
    """The errors Problem.build finds in the raw document once its entries are numbers: the
    shapes of A, B and each C, and, where every id is usable, the node ids and the edge list."""
    system = data.get("system") if isinstance(data, dict) else None
    nodes = data.get("nodes") if isinstance(data, dict) else None
    if not isinstance(system, dict) or not isinstance(nodes, list):
        return []
    a = _numbers_or_zero(system.get("A"))
    if a is None:
        return []  # without A there is nothing to compare the other shapes with
    b = _numbers_or_zero(system.get("B")) if system.get("B") is not None else None
    cs = [(_numbers_or_zero(node.get("C")) if isinstance(node, dict) else None) or [] for node in nodes]
    ids = _ids([node.get("id") if isinstance(node, dict) else None for node in nodes])
    edge_list = data.get("edges") if isinstance(data.get("edges"), list) else []
    ends = [edge.get(end) if isinstance(edge, dict) else None for edge in edge_list for end in ("source", "target")]
    texts = _ids(ends) if ids is not None else None
    edges = list(zip(texts[::2], texts[1::2], strict=True)) if texts else []
    given = [form for form in GRAPH_FORMS if data.get(form) is not None]
    missing = [] if given else missing_graph(len(nodes))
    try:
        # shapes alone: the size limits are the service's and come with ProblemDocument.to_problem
        Problem.build(a, cs, edges, B=b, node_ids=ids, limits=ProblemLimits.unbounded())
    except ProblemError as error:
        return missing + error.errors
    return missing


def _ids(values: list[Any]) -> list[str] | None:
    """The values as text when each is a usable id (else None: pydantic names the others)."""
    if not all(isinstance(v, str | int) and not isinstance(v, bool) for v in values):
        return None
    return [str(v) for v in values]


def _location(field: str) -> tuple[str | int, ...]:
    """``nodes[3].C`` → ``("nodes", 3, "C")``, the inverse of :func:`field_path`."""
    return tuple(int(part) if part.isdigit() else part for part in re.findall(r"[^.\[\]]+", field))
