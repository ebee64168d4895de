"""The Problem of a stored problem document, and the limits its design runs under."""

from __future__ import annotations

from typing import Any

from dse_engine import DesignLimits, Problem, ProblemLimits, parse_problem
from dse_engine.synthesis import ladder
from service.db.models import Design

# A stored problem passed the limits in force when it was submitted; today's
# limits must not make it unreadable or stop it from running (the unbounded limits).


def run_limits(problem: Problem) -> DesignLimits:
    """The limits a stored design runs under: :func:`dse_engine.synthesis.ladder.run_limits` with the accepted ones."""
    return ladder.run_limits(problem.options, DesignLimits(), DesignLimits.unbounded())


def accepted_problem(document: dict[str, Any]) -> Problem:
    """The Problem of a stored (already validated) problem document, options included."""
    return parse_problem(document, ProblemLimits.unbounded())


def stored_problem(design: Design) -> Problem:
    return accepted_problem(design.problem)
