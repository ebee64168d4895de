"""The memory settings: each worker's share of the machine (DSE_WORKER_MEMORY_MB) and what a design plans for
(DSE_DESIGN_MEMORY_MB), which the worker that runs it decides."""

from __future__ import annotations

import pytest
from service_problems import quick

from dse_engine.model.limits import DEFAULT_MEMORY_BUDGET_MB, machine_memory_mb
from service.config import Settings
from service.store.problems import accepted_problem, limits_document, run_limits


def test_the_memory_budget_is_the_running_workers_not_the_stored_one() -> None:
    stored = limits_document(Settings(worker_memory_mb=4096, design_memory_mb=3000).design_limits)
    assert stored["memory_budget_mb"] == 3000  # what the accepting server planned for
    problem = accepted_problem(quick())
    assert run_limits(problem, stored, 700).memory_budget_mb == 700  # the running worker's own
    assert run_limits(problem, stored).memory_budget_mb == DEFAULT_MEMORY_BUDGET_MB  # this machine's default
    assert run_limits(problem, None, 700).memory_budget_mb == 700


def test_by_default_each_worker_gets_a_share_of_the_machine_and_a_design_what_its_baseline_leaves() -> None:
    assert Settings(workers=2).worker_memory_mb == max(512, int(0.75 * machine_memory_mb() / 2))
    assert Settings(workers=10_000).worker_memory_mb == 512
    assert Settings(worker_memory_mb=1024).design_budget_mb == 1024 - 350
    assert Settings(worker_memory_mb=1024).design_limits.memory_budget_mb == 1024 - 350
    assert Settings(worker_memory_mb=1024, design_memory_mb=100_000).design_limits.memory_budget_mb == 100_000
    with pytest.raises(ValueError, match="worker_memory_mb"):
        Settings(worker_memory_mb=100)
