"""Other stored designs of the same problem beside this one, showing only what differs.

"The same problem" is the same plant, sensors and graph (the document without its ``options``); the fields
compared are the options and the figures of the result. Only the caller's latest :data:`SCANNED` designs are
searched, so that the page stays quick however many designs there are.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from service.api.lookups import find_design
from service.store.records import DesignRecord
from service.ui.auth import UiDesigns
from service.ui.templating import page
from service.ui.views import number, total_mse

router = APIRouter(prefix="/designs")
SCANNED = 200
MOST_SHOWN = 8


def _problem_without_options(design: DesignRecord) -> dict[str, Any]:
    return {key: value for key, value in design.problem.items() if key != "options"}


def _fields(design: DesignRecord) -> dict[str, str]:
    """The compared fields of a design, as text: its options, then its outcome and figures."""
    options = design.problem.get("options") or {}
    fields = {f"options.{key}": str(value) for key, value in sorted(options.items())}
    fields.update(
        {
            "status": str(design.status),
            "outcome": design.outcome or "—",
            "ρ(S)": number((design.verification or {}).get("spectral_radius")),
            "Σ MSE": number(total_mse(design.performance)),
            "loss margin": number((design.performance or {}).get("loss_margin"), 3),
            "iterations": str(design.iterations) if design.iterations is not None else "—",
            "seconds": number(design.seconds, 3),
        }
    )
    return fields


@router.get("/{design_id}/comparison", response_class=HTMLResponse)
def comparison(request: Request, design_id: int, designs: UiDesigns) -> HTMLResponse:
    design = find_design(designs, design_id)
    problem = _problem_without_options(design)
    recent, _ = designs.page(None, SCANNED, 0)
    others = [other for other in recent if other.id != design.id and _problem_without_options(other) == problem]
    shown = [design, *others[:MOST_SHOWN]]
    table = [_fields(item) for item in shown]
    names = list(dict.fromkeys(name for fields in table for name in fields))
    differing = [name for name in names if len({fields.get(name, "—") for fields in table}) > 1]
    rows = [(name, [fields.get(name, "—") for fields in table]) for name in differing]
    return page(request, "_comparison.html", shown=shown, rows=rows, more=len(others) - len(shown) + 1, scanned=SCANNED)
