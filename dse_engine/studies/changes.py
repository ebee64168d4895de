"""Single changes to a design problem: one edge or one sensor row added or removed.

A change is what a study tries (:mod:`dse_engine.studies.study`). Its JSON form::

    {"kind": "add_edge" | "remove_edge" | "punctual_edge" | "reliable_edge", "source": "2", "target": "4"}
    {"kind": "add_sensor" | "remove_sensor", "node": "4", "row": [0, 1, 0, 0, 0]}

Node ids are the problem's own (strings); ``row`` is one row of C_i, length n. ``punctual_edge`` makes a late
edge (options.link_delay) deliver on time, ``reliable_edge`` makes a lossy edge (options.link_loss, independent or
bursty) lose nothing, everything else kept: which edge is worth making faster, or reliable. A kind
may be spelled with hyphens too (``add-edge``, as the command line takes it), in a kind
name or a change's ``kind``; :func:`canonical` turns it into the form above.
:func:`candidate_changes` turns a request — kind names, each meaning every candidate
of that kind, and explicit changes — into the validated list; :func:`apply_change`
builds the candidate problem.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from dse_engine.errors import FieldError, ProblemError, field_path
from dse_engine.model.limits import ProblemLimits
from dse_engine.model.noise import NoiseSpec
from dse_engine.model.problem import Problem

CHANGE_KINDS = ("add_edge", "add_sensor", "remove_edge", "remove_sensor", "punctual_edge", "reliable_edge")
ROW_TOLERANCE = 1e-9  # relative: a row equal to an existing one, or in the span of C_i


class EdgeChange(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    kind: Literal["add_edge", "remove_edge", "punctual_edge", "reliable_edge"]
    source: str = Field(description="Node whose estimate is sent.")
    target: str = Field(description="Node that receives it.")


class SensorChange(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    kind: Literal["add_sensor", "remove_sensor"]
    node: str = Field(description="The node whose output matrix C_i gains or loses the row.")
    row: list[float] = Field(description="One row of C_i, of length n.")


Change = Annotated[EdgeChange | SensorChange, Field(discriminator="kind")]
CHANGE = TypeAdapter(Change)
ChangeRequest = Sequence[str | dict[str, Any] | EdgeChange | SensorChange]


def canonical(entry: Any) -> Any:
    """A request entry with its kind spelled with underscores: 'add-edge' → 'add_edge'.

    ``entry`` is a kind name or an explicit change (a dict with ``kind``); anything else
    comes back as it is, for :func:`candidate_changes` to refuse.
    """
    if isinstance(entry, str):
        return entry.replace("-", "_")
    if isinstance(entry, Mapping) and isinstance(entry.get("kind"), str):
        return {**entry, "kind": canonical(entry["kind"])}
    return entry


def _in_row_space(C: np.ndarray, row: np.ndarray) -> bool:
    """Whether ``row`` adds nothing to what C measures (it is a combination of C's rows)."""
    if C.shape[0] == 0:
        return False
    stacked = np.vstack([C, row])
    tol = ROW_TOLERANCE * max(1.0, float(np.linalg.norm(stacked, 2)))
    return np.linalg.matrix_rank(stacked, tol=tol) <= np.linalg.matrix_rank(C, tol=tol)


def _row_index(C: np.ndarray, row: np.ndarray) -> int | None:
    """The first row of C equal to ``row`` (within tolerance), if any."""
    scale = max(1.0, float(np.max(np.abs(row))))
    for k in range(C.shape[0]):
        if np.max(np.abs(C[k] - row)) <= ROW_TOLERANCE * scale:
            return k
    return None


def _all_of_kind(problem: Problem, kind: str) -> list[EdgeChange | SensorChange]:
    ids, n = problem.node_ids, problem.n_states
    edges = set(problem.edges)
    if kind == "add_edge":
        return [
            EdgeChange(kind=kind, source=ids[s], target=ids[t])
            for s in range(problem.n_nodes)
            for t in range(problem.n_nodes)
            if s != t and (s, t) not in edges
        ]
    if kind == "remove_edge":
        return [EdgeChange(kind=kind, source=ids[s], target=ids[t]) for s, t in problem.edges]
    if kind == "punctual_edge":
        late = problem.link_delays or (0,) * len(problem.edges)
        pairs = [pair for pair, d in zip(problem.edges, late, strict=True) if d]
        return [EdgeChange(kind=kind, source=ids[s], target=ids[t]) for s, t in pairs]
    if kind == "reliable_edge":
        loss = problem.link_loss if problem.link_loss is not None else np.zeros(len(problem.edges))
        pairs = [pair for pair, p in zip(problem.edges, loss, strict=True) if p > 0]
        return [EdgeChange(kind=kind, source=ids[s], target=ids[t]) for s, t in pairs]
    if kind == "add_sensor":
        unit = np.eye(n)
        return [
            SensorChange(kind=kind, node=ids[i], row=unit[k].tolist())
            for i in range(problem.n_nodes)
            for k in range(n)
            if not _in_row_space(problem.C[i], unit[k])  # a row the node already measures adds nothing
        ]
    return [SensorChange(kind=kind, node=ids[i], row=c.tolist()) for i, C in enumerate(problem.C) for c in C]


def _check(problem: Problem, change: EdgeChange | SensorChange, path: str) -> list[FieldError]:
    """What makes an explicit change impossible on ``problem``; paths like ``changes[2].source``."""
    index = {node_id: i for i, node_id in enumerate(problem.node_ids)}
    if isinstance(change, EdgeChange):
        unknown = [
            FieldError(f"{path}.{end}", f"{path}.{end} '{node_id}' is not a node")
            for end, node_id in (("source", change.source), ("target", change.target))
            if node_id not in index
        ]
        if unknown:
            return unknown
        pair = (index[change.source], index[change.target])
        arrow = f"{change.source}→{change.target}"
        if pair[0] == pair[1]:
            return [
                FieldError(path, f"{path} is a self-loop on '{change.source}'; a node always uses its own estimate")
            ]
        present = pair in set(problem.edges)
        if change.kind == "add_edge" and present:
            return [FieldError(path, f"{path}: edge {arrow} is already in the graph")]
        if change.kind in ("remove_edge", "punctual_edge", "reliable_edge") and not present:
            return [FieldError(path, f"{path}: edge {arrow} is not in the graph")]
        if change.kind == "punctual_edge" and not _delay(problem, pair):
            return [FieldError(path, f"{path}: edge {arrow} is not late (options.link_delay gives it 0 steps)")]
        if change.kind == "reliable_edge" and not _loss(problem, pair) > 0:
            return [FieldError(path, f"{path}: edge {arrow} loses nothing (options.link_loss gives it 0)")]
        return []
    if change.node not in index:
        return [FieldError(f"{path}.node", f"{path}.node '{change.node}' is not a node")]
    n = problem.n_states
    if len(change.row) != n:
        return [FieldError(f"{path}.row", f"{path}.row has {len(change.row)} entries; A is {n}×{n}")]
    row = np.array(change.row, dtype=np.float64)
    if not np.all(np.isfinite(row)):
        return [FieldError(f"{path}.row", f"{path}.row has non-finite entries")]
    C = problem.C[index[change.node]]
    if change.kind == "add_sensor":
        if not np.any(row):
            return [FieldError(f"{path}.row", f"{path}.row is zero; a sensor must measure something")]
        if _in_row_space(C, row):
            return [FieldError(f"{path}.row", f"{path}.row adds nothing: node {change.node} already measures it")]
    elif _row_index(C, row) is None:
        return [FieldError(f"{path}.row", f"{path}.row is not a row of node {change.node}'s C")]
    return []


def _delay(problem: Problem, pair: tuple[int, int]) -> int:
    """The steps edge ``pair`` (source, target indices) delivers late."""
    late = problem.link_delays
    return 0 if late is None else late[problem.edges.index(pair)]


def _loss(problem: Problem, pair: tuple[int, int]) -> float:
    """The (mean) probability that edge ``pair`` (source, target indices) loses a message."""
    loss = problem.link_loss
    return 0.0 if loss is None else float(loss[problem.edges.index(pair)])


def _per_edge(problem: Problem, value: Any, default: Any) -> dict[str, Any]:
    """A per-edge option as {'<source>-><target>': value} for every edge of ``problem``: a dict gives its own
    (``default`` for the edges it does not list), any other form applies to every edge."""
    ids = problem.node_ids
    keys = [f"{ids[s]}->{ids[t]}" for s, t in problem.edges]
    if isinstance(value, BaseModel):  # a chain for every edge, as the document spells it
        value = value.model_dump(exclude_none=True)
    if isinstance(value, dict) and "model" not in value:
        return {key: value.get(key, default) for key in keys}
    return dict.fromkeys(keys, value)


def _without_edge_key(value: Any, key: str) -> Any:
    """A per-edge option ({'<source>-><target>': value}) without ``key``; any other form as it is."""
    if isinstance(value, dict) and key in value:
        return {k: v for k, v in value.items() if k != key}
    return value


def candidate_changes(problem: Problem, request: ChangeRequest) -> list[EdgeChange | SensorChange]:
    """The changes a request names, validated against ``problem``, in request order.

    Each entry is a kind name (every candidate of that kind: every absent ordered pair
    for add_edge, every unit row e_kᵀ a node does not yet measure for add_sensor, every
    edge or sensor row for the removals, every late edge for punctual_edge, every lossy edge for
    reliable_edge) or one explicit change; a kind may be spelled with hyphens (:func:`canonical`). Repeats are dropped.

    Raises
    ------
    ProblemError
        With every invalid entry, each field named like ``changes[2].source``.
    """
    errors: list[FieldError] = []
    chosen: list[EdgeChange | SensorChange] = []
    for k, given in enumerate(request):
        path = f"changes[{k}]"
        entry = canonical(given)
        if isinstance(entry, str):
            if entry not in CHANGE_KINDS:
                errors.append(FieldError(path, f"{path} '{given}' is not one of {', '.join(CHANGE_KINDS)}"))
            else:
                chosen.extend(_all_of_kind(problem, entry))
            continue
        try:
            change = entry if isinstance(entry, EdgeChange | SensorChange) else CHANGE.validate_python(entry)
        except ValidationError as error:
            for item in error.errors(include_url=False):
                location = tuple(item["loc"])
                if location and location[0] in CHANGE_KINDS:  # the union's tag, not a field
                    location = location[1:]
                field = f"{path}.{field_path(location)}" if location else path
                errors.append(FieldError(field, f"{field}: {item['msg']}"))
            continue
        found = _check(problem, change, path)
        errors.extend(found)
        if not found:
            chosen.append(change)
    if not errors and not chosen:
        errors.append(FieldError("changes", "changes names no candidate for this problem"))
    if errors:
        raise ProblemError(errors)
    unique: dict[str, EdgeChange | SensorChange] = {}
    for change in chosen:
        unique.setdefault(change.model_dump_json(), change)
    return list(unique.values())


def _noise_after(spec: NoiseSpec | None, problem: Problem, node: int, change: SensorChange) -> NoiseSpec | None:
    """options.noise for the candidate: a node's measurement covariance follows its rows.

    Only a covariance given as a matrix must change. A removed row drops its row and
    column; an added row is assumed independent of the others with the node's largest
    variance (a cautious guess: the document says nothing about a sensor it lacks; 0 if it had none).
    """
    if spec is None or not isinstance(spec.measurement, dict | list):
        return spec
    ids = problem.node_ids
    if isinstance(spec.measurement, list):  # one matrix for every node: make it per node first
        measurement: dict[str, Any] = dict.fromkeys(ids, spec.measurement)
    else:
        measurement = dict(spec.measurement)
    value = measurement.get(ids[node])
    if not isinstance(value, list):
        return spec.model_copy(update={"measurement": measurement})
    p = problem.C[node].shape[0]
    sigma = np.array(value, dtype=np.float64).reshape(p, p)
    if change.kind == "add_sensor":
        variance = float(np.max(np.diag(sigma))) if sigma.size else 0.0
        grown = np.zeros((sigma.shape[0] + 1,) * 2)
        grown[:-1, :-1], grown[-1, -1] = sigma, variance
        measurement[ids[node]] = grown.tolist()
    else:
        k = _row_index(problem.C[node], np.array(change.row))
        kept = np.delete(np.delete(sigma, k, axis=0), k, axis=1)
        measurement[ids[node]] = kept.tolist() if kept.size else 0.0
    return spec.model_copy(update={"measurement": measurement})


def apply_change(problem: Problem, change: EdgeChange | SensorChange, limits: ProblemLimits | None = None) -> Problem:
    """The problem with ``change`` made; options are kept (a noise matrix follows the rows, a removed edge's
    link_loss and link_delay go with it, a punctual edge's delay and a reliable edge's loss become 0).

    ``change`` must come from :func:`candidate_changes` for this problem.
    """
    ids = problem.node_ids
    edges = [(ids[s], ids[t]) for s, t in problem.edges]
    C = list(problem.C)
    options = problem.options
    if isinstance(change, EdgeChange):
        pair = (change.source, change.target)
        key = f"{pair[0]}->{pair[1]}"
        if change.kind == "punctual_edge":
            delays = {**_per_edge(problem, options.link_delay, 0), key: 0}
            options = options.model_validate({**options.model_dump(), "link_delay": delays})
        elif change.kind == "reliable_edge":
            losses = {**_per_edge(problem, options.link_loss, 0.0), key: 0.0}
            options = options.model_validate({**options.model_dump(), "link_loss": losses})
        else:
            edges = [*edges, pair] if change.kind == "add_edge" else [edge for edge in edges if edge != pair]
        if change.kind == "remove_edge":  # a removed edge's loss and delay go with it (an added edge has the default)
            loss, delay = _without_edge_key(options.link_loss, key), _without_edge_key(options.link_delay, key)
            options = options.model_copy(update={"link_loss": loss, "link_delay": delay})
    else:
        node = ids.index(change.node)
        row = np.array(change.row, dtype=np.float64)
        if change.kind == "add_sensor":
            C[node] = np.vstack([C[node], row])
        else:
            C[node] = np.delete(C[node], _row_index(C[node], row), axis=0)
        noise = _noise_after(options.noise, problem, node, change)
        if noise is not options.noise:
            options = options.model_copy(update={"noise": noise})
    return Problem.build(C=C, edges=edges, node_ids=ids, options=options, limits=limits, **problem.given_plant())
