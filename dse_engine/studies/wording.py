"""Changes and a study's progress in words, for terminals and charts.

Each function takes a model (:class:`~dse_engine.studies.changes.EdgeChange`,
:class:`~dse_engine.studies.study.CandidateResult`, :class:`~dse_engine.studies.study.Progress`)
or its JSON form (a dict, as ``GET /studies/{id}`` returns it), and this module
imports nothing numeric: ``dse advise --server`` prints the lines ``dse advise``
prints without loading numpy or cvxpy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def _get(item: Any, name: str) -> Any:
    """A field of a model or of its JSON form (None where that form leaves it out)."""
    return item.get(name) if isinstance(item, Mapping) else getattr(item, name)


def _row_text(row: Sequence[float]) -> str:
    """x_k for a unit row e_kᵀ, else the row itself."""
    nonzero = [k for k, value in enumerate(row) if value != 0]
    if len(nonzero) == 1 and row[nonzero[0]] == 1:
        return f"x_{nonzero[0] + 1}"
    return "[" + ", ".join(f"{value:g}" for value in row) + "]"


def _is_edge(change: Any) -> bool:
    return str(_get(change, "kind")).endswith("edge")


def _adds(change: Any) -> bool:
    return str(_get(change, "kind")).startswith("add")


def _punctual(change: Any) -> bool:
    return _get(change, "kind") == "punctual_edge"


def _reliable(change: Any) -> bool:
    return _get(change, "kind") == "reliable_edge"


def describe(change: Any) -> str:
    """The change in words: 'adding edge 2→4', 'adding a sensor of x_2 at node 4', 'making edge 2→4 punctual'."""
    if _punctual(change):
        return f"making edge {_get(change, 'source')}→{_get(change, 'target')} deliver on time"
    if _reliable(change):
        return f"making edge {_get(change, 'source')}→{_get(change, 'target')} lose no message"
    verb = "adding" if _adds(change) else "removing"
    if _is_edge(change):
        return f"{verb} edge {_get(change, 'source')}→{_get(change, 'target')}"
    row, node = _row_text(_get(change, "row")), _get(change, "node")
    if _adds(change):
        return f"{verb} a sensor of {row} at node {node}"
    return f"{verb} node {node}'s sensor of {row}"


def label(change: Any) -> str:
    """A short name for charts, with its verb: 'add 2→4', 'remove 2→4', 'add x_2 at 4', 'remove x_2 at 4',
    'on time 2→4'."""
    if _punctual(change):
        return f"on time {_get(change, 'source')}→{_get(change, 'target')}"
    if _reliable(change):
        return f"reliable {_get(change, 'source')}→{_get(change, 'target')}"
    verb = "add" if _adds(change) else "remove"
    if _is_edge(change):
        return f"{verb} {_get(change, 'source')}→{_get(change, 'target')}"
    return f"{verb} {_row_text(_get(change, 'row'))} at {_get(change, 'node')}"


SUPERSCRIPTS = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def number(value: float) -> str:
    """A figure to 3 digits, '1.0·10⁷' beyond [10⁻³, 10⁴): floors span many decades."""
    if value == 0 or 1e-3 <= abs(value) < 1e4:
        return f"{value:.3g}"
    mantissa, exponent = f"{value:.1e}".split("e")
    return f"{mantissa}·10{str(int(exponent)).translate(SUPERSCRIPTS)}"


def times(ratio: float) -> str:
    """A ratio to 2 digits: '100×', '3.2×'."""
    return f"{float(f'{ratio:.2g}'):g}×"


def floors_text(floors: Any) -> list[str]:
    """The design-independent floors in words: the information floor with noise, else the rate floor; the loss floor."""
    if floors is None:
        return []
    information = _get(floors, "information_floor")
    first = (
        f"information floor {number(information)}"
        if information is not None
        else f"rate floor {number(_get(floors, 'rate_floor'))}"
    )
    return [first, f"loss floor {number(_get(floors, 'loss_floor'))}"]


def progress_line(result: Any, progress: Any) -> str:
    """One line per finished candidate, for a terminal:
    '[3/35] adding edge 2→4: feasible, ρ(S) = 0.67, rate floor 0, loss floor 0.01'."""
    rho, mse = _get(result, "spectral_radius"), _get(result, "mse")
    figures_text = [f"ρ(S) = {rho:.3g}"] if rho is not None else []
    if mse is not None:
        figures_text.append(f"MSE = {number(mse)}")
    tail = ", ".join([str(_get(result, "outcome")), *figures_text, *floors_text(_get(result, "floors"))])
    return f"[{_get(progress, 'done')}/{_get(progress, 'total')}] {describe(_get(result, 'change'))}: {tail}"
