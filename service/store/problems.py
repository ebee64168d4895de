"""The Problem of a stored problem document, and the limits its design runs under."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import asdict, fields
from typing import Any

from dse_engine import Limits, Problem, parse_problem
from dse_engine.synthesis import ladder
from service.store.records import DesignRecord

# A stored problem passed the limits in force when it was submitted; today's
# limits must not make it unreadable or stop it from running.
ACCEPTED = Limits(**{limit.name: sys.maxsize for limit in fields(Limits)})


def limits_document(limits: Limits) -> dict[str, int]:
    """The limits as the designs row stores them: by field name."""
    return asdict(limits)


def run_limits(problem: Problem, submitted: Mapping[str, int] | None = None) -> Limits:
    """The limits a stored design runs under: those the server had when it was submitted (:func:`limits_document`),
    which accepted it, so that ``auto`` routes as the server was configured; for a design stored without them,
    :func:`dse_engine.synthesis.ladder.run_limits` with the engine's defaults and the accepted ones."""
    if submitted is None:
        return ladder.run_limits(problem.options, Limits(), ACCEPTED)
    return Limits(**{limit.name: submitted[limit.name] for limit in fields(Limits) if limit.name in submitted})


def accepted_problem(document: dict[str, Any]) -> Problem:
    """The Problem of a stored (already validated) problem document, options included."""
    return parse_problem(document, ACCEPTED)


def stored_problem(design: DesignRecord) -> Problem:
    return accepted_problem(design.problem)
