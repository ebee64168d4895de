"""The Problem of a stored problem document, and the limits its design runs under."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, fields, replace
from typing import Any

from dse_engine import DesignLimits, Problem, ProblemLimits, parse_problem
from dse_engine.model.limits import DEFAULT_MEMORY_BUDGET_MB
from dse_engine.synthesis import ladder
from service.store.records import DesignRecord

# A stored problem passed the limits in force when it was submitted; today's limits must not make it unreadable
# or stop it from running (the unbounded limits).


def limits_document(limits: DesignLimits) -> dict[str, int]:
    """The design limits as the designs row stores them: by field name."""
    return asdict(limits)


def run_limits(
    problem: Problem, submitted: Mapping[str, int] | None = None, memory_budget_mb: int | None = None
) -> DesignLimits:
    """The limits a stored design runs under: those the server had when it was submitted (:func:`limits_document`),
    which accepted it, so that ``auto`` routes as the server was configured; for a design stored without them,
    :func:`dse_engine.synthesis.ladder.run_limits` with the engine's defaults and the accepted ones.

    The memory budget is the exception: the machine that runs the design decides it, so the stored one is ignored
    and ``memory_budget_mb`` is the running worker's (its DSE_DESIGN_MEMORY_MB), or where none is given the engine's
    default on this machine."""
    if submitted is None:
        limits = ladder.run_limits(problem.options, DesignLimits(), DesignLimits.unbounded())
    else:
        known = {limit.name for limit in fields(DesignLimits)}
        limits = DesignLimits(**{name: value for name, value in submitted.items() if name in known})
    return replace(limits, memory_budget_mb=DEFAULT_MEMORY_BUDGET_MB if memory_budget_mb is None else memory_budget_mb)


def accepted_problem(document: dict[str, Any]) -> Problem:
    """The Problem of a stored (already validated) problem document, options included."""
    return parse_problem(document, ProblemLimits.unbounded())


def stored_problem(design: DesignRecord) -> Problem:
    return accepted_problem(design.problem)
