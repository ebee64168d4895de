"""Shared fixtures: design results of the paper's cases are computed once per session."""

from __future__ import annotations

import os
from pathlib import Path

# One OpenBLAS thread per process, as the docs advise for a loaded machine: the suite
# runs designs in two processes at once on two cores (a study's pool, a server and its
# workers), and oversubscribed BLAS threads made each small SDP of the paper's example
# about 1.5× slower. Set before numpy is imported, inherited by every process the tests
# start; a value already in the environment is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _has_avx2() -> bool:
    try:
        return " avx2" in Path("/proc/cpuinfo").read_text(encoding="utf-8")
    except OSError:
        return False


# OpenBLAS picks its kernels by CPU (Clarabel's PSD cones go through it, by scipy's LAPACK), and the paper's
# ill-conditioned SDPs (G_a's Q spans nine decades) end at visibly different gains with different kernels: G_a's
# default ρ(S) is 0.6627 with the AVX2 kernels and 0.6463 with the Sandy Bridge ones on one AMD EPYC machine, and
# was 0.6399 on an earlier machine. Where the CPU has AVX2, the AVX2 (Haswell) kernels are used, as
# benchmarks/docs_figures.sh does, so that the documented figures are measured again with the kernels that made them.
if _has_avx2():
    os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")

import json
from dataclasses import dataclass

import pytest

from dse_engine import DesignOptions, Problem, design, paper_problem, problem_to_document
from dse_engine.studies.changes import Change, EdgeChange, SensorChange, apply_change
from dse_engine.studies.study import StudyDocument, study
from dse_engine.synthesis.result import DesignResult

EDGE_24 = EdgeChange(kind="add_edge", source="2", target="4")  # G_a with it is G_b
C4_PRIME = SensorChange(kind="add_sensor", node="4", row=[0, 1, 0, 0, 0])  # node 4 also measures x_2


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


@dataclass(frozen=True)
class PaperStory:
    """The study of the paper's story: G_a from the paper's start (the LMI), with its two changes."""

    problem: Problem
    document: StudyDocument
    changes = (EDGE_24, C4_PRIME)

    def design_of(self, change: Change) -> tuple[Problem, DesignResult]:
        """A candidate's own problem and its design, read back from the RESULT.json the study kept."""
        (candidate,) = [r for r in self.document.results if r.change == change]
        assert candidate.result is not None, "the study keeps every candidate's RESULT.json"
        return apply_change(self.problem, change), DesignResult.model_validate(candidate.result)

    def gb(self) -> tuple[Problem, DesignResult]:
        """G_b (G_a with edge 2→4, appended last to its edge list) and its design from the LMI start."""
        return self.design_of(EDGE_24)


@pytest.fixture(scope="session")
def paper_story() -> PaperStory:
    """Algorithm 1 from the LMI start on G_a, G_b (edge 2→4) and G_a with C4′, as one study on two workers.

    Each of the three designs is one to two minutes of CCL iterations, so they run once per session:
    tests/test_studies.py, the one module that reads it (so that a parallel run computes it once), asserts on the
    study and on the design of its 2→4 candidate, which is Algorithm 1 on G_b.
    """
    problem = paper_problem("ga").with_options(DesignOptions(start="lmi"))
    return PaperStory(problem, study(problem, list(PaperStory.changes), workers=2))


@pytest.fixture
def gb_files(tmp_path, paper_designs) -> tuple[Path, Path]:
    """The paper's G_b as PROBLEM.json and its default design as RESULT.json, for the CLI tests."""
    problem, result = paper_designs("gb")
    problem_path = tmp_path / "problem.json"
    problem_path.write_text(json.dumps(problem_to_document(problem)), encoding="utf-8")
    result_path = tmp_path / "result.json"
    result_path.write_text(json.dumps(result.to_document()), encoding="utf-8")
    return problem_path, result_path
