"""Shared fixtures: design results of the paper's cases are computed once per session."""

from __future__ import annotations

import pytest

from dse_engine import DesignOptions, design, paper_problem


@pytest.fixture(scope="session")
def paper_designs():
    """Default-option designs of the three paper cases, keyed by case name."""
    cache = {}

    def get(case: str):
        if case not in cache:
            problem = paper_problem(case)
            cache[case] = (problem, design(problem))
        return cache[case]

    return get


@pytest.fixture(scope="session")
def paper_algorithm_1():
    """Designs with the paper's own start (the LMI (iter_LMI)), keyed by (case, max_iterations)."""
    cache = {}

    def get(case: str, max_iterations: int = 100):
        key = (case, max_iterations)
        if key not in cache:
            problem = paper_problem(case)
            options = DesignOptions(start="lmi", max_iterations=max_iterations)
            cache[key] = (problem, design(problem, options))
        return cache[key]

    return get
