"""Shared fixtures: design results of the paper's cases are computed once per session."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dse_engine import DesignOptions, design, paper_problem, problem_to_document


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


@pytest.fixture
def gb_files(tmp_path, paper_designs) -> tuple[Path, Path]:
    """The paper's G_b as PROBLEM.json and its default design as RESULT.json, for the CLI tests."""
    problem, result = paper_designs("gb")
    problem_path = tmp_path / "problem.json"
    problem_path.write_text(json.dumps(problem_to_document(problem)), encoding="utf-8")
    result_path = tmp_path / "result.json"
    result_path.write_text(json.dumps(result.to_document()), encoding="utf-8")
    return problem_path, result_path
