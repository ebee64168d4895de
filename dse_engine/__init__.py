"""dse_engine: distributed observer design for discrete-time LTI systems.

A pure numerical library (numpy, scipy, cvxpy, Clarabel, matplotlib): no web
framework and no database. Typical use::

    from dse_engine import paper_problem, analyze, design, simulate, error_plot, gains_to_mat
    problem = paper_problem("gb")
    analyze(problem).to_dict()
    print(plan(problem))                      # the programs design will try, solving nothing
    result = design(problem)                  # Algorithm 1, verified
    simulation = simulate(problem, result.gains, steps=60)
    png = error_plot(simulation)              # like the paper's Fig. 3
    noise = {"process": 0.01, "measurement": 0.1}
    noisy = simulate_stochastic(problem, result.gains, 1000, StochasticOptions(noise=noise, runs=100))
    comparison = compare(problem, {"design": result.gains}, ComparisonOptions(noise=noise))
    mat = gains_to_mat(problem, result.gains) # for MATLAB's load
    advice = study(problem, ["remove_edge"])  # which edges are essential
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what type checkers and IDEs see; at run time __getattr__ imports each name on first use
    from dse_engine.baselines.comparison import ComparisonOptions, ComparisonResult, compare
    from dse_engine.checks.analysis import Analysis, AnalysisReport, analyze
    from dse_engine.checks.critical_curve import CriticalCurve, critical_curve
    from dse_engine.checks.delays import DelayFigures, delay_figures
    from dse_engine.checks.information_floor import information_floor_mse
    from dse_engine.checks.quality import Certificate, Performance
    from dse_engine.checks.random_delays import RandomDelayFigures, random_delay_figures
    from dse_engine.checks.verification import Verification, verify
    from dse_engine.errors import DseError, ExportError, FieldError, GainsError, PlotError, ProblemError
    from dse_engine.examples import paper_document, paper_problem
    from dse_engine.io.exports import gains_to_mat, gains_to_npz
    from dse_engine.io.plots import comparison_plot, convergence_plot, error_plot, ranking_plot
    from dse_engine.model.document import ProblemDocument, load_problem, parse_problem, problem_to_document
    from dse_engine.model.gains import Gains, GainsDocument, error_matrix
    from dse_engine.model.limits import ProblemLimits
    from dse_engine.model.noise import Noise
    from dse_engine.model.options import DesignOptions, NoiseSpec
    from dse_engine.model.problem import Problem
    from dse_engine.model.weights import consensus_weights, reweight
    from dse_engine.simulation.deterministic import SimulationDocument, SimulationResult, simulate
    from dse_engine.simulation.stochastic import (
        StochasticLimits,
        StochasticOptions,
        StochasticResult,
        simulate_stochastic,
    )
    from dse_engine.studies.changes import EdgeChange, SensorChange, apply_change, candidate_changes
    from dse_engine.studies.study import CandidateResult, StudyDocument, study
    from dse_engine.synthesis.delay_design import design_for_delays
    from dse_engine.synthesis.design import design
    from dse_engine.synthesis.ladder import DesignLimits, Plan, Rung, plan, refusals
    from dse_engine.synthesis.outcomes import Outcome, StopReason
    from dse_engine.synthesis.result import DesignResult, IterationRecord

# The submodule that defines each public name: importing the package loads none of them (PEP 562), so that
# `import dse_engine` (and the `dse` command line) does not pay for cvxpy, scipy and matplotlib until used.
_EXPORTS: dict[str, tuple[str, ...]] = {
    "synthesis.design": ("design",),
    "checks.analysis": ("Analysis", "AnalysisReport", "analyze"),
    "baselines.comparison": ("ComparisonOptions", "ComparisonResult", "compare"),
    "studies.changes": ("EdgeChange", "SensorChange", "apply_change", "candidate_changes"),
    "model.document": ("ProblemDocument", "load_problem", "parse_problem", "problem_to_document"),
    "errors": ("DseError", "ExportError", "FieldError", "GainsError", "PlotError", "ProblemError"),
    "examples": ("paper_document", "paper_problem"),
    "io.exports": ("gains_to_mat", "gains_to_npz"),
    "model.gains": ("Gains", "GainsDocument", "error_matrix"),
    "synthesis.ladder": ("DesignLimits", "Plan", "Rung", "plan", "refusals"),
    "model.noise": ("Noise",),
    "model.options": ("DesignOptions", "NoiseSpec"),
    "io.plots": ("comparison_plot", "convergence_plot", "error_plot", "ranking_plot"),
    "model.limits": ("ProblemLimits",),
    "model.problem": ("Problem",),
    "checks.quality": ("Certificate", "Performance"),
    "synthesis.result": ("DesignResult", "IterationRecord"),
    "synthesis.outcomes": ("Outcome", "StopReason"),
    "simulation.deterministic": ("SimulationDocument", "SimulationResult", "simulate"),
    "simulation.stochastic": ("StochasticLimits", "StochasticOptions", "StochasticResult", "simulate_stochastic"),
    "studies.study": ("CandidateResult", "StudyDocument", "study"),
    "checks.verification": ("Verification", "verify"),
    "model.weights": ("consensus_weights", "reweight"),
    "checks.delays": ("DelayFigures", "delay_figures"),
    "checks.random_delays": ("RandomDelayFigures", "random_delay_figures"),
    "synthesis.delay_design": ("design_for_delays",),
    "checks.critical_curve": ("CriticalCurve", "critical_curve"),
    "checks.information_floor": ("information_floor_mse",),
}
_SUBMODULE = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name: str) -> Any:
    module = _SUBMODULE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later look-ups do not come here
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


__all__ = [
    "Analysis",
    "AnalysisReport",
    "CandidateResult",
    "Certificate",
    "ComparisonOptions",
    "ComparisonResult",
    "CriticalCurve",
    "DelayFigures",
    "DesignLimits",
    "DesignOptions",
    "DesignResult",
    "DseError",
    "EdgeChange",
    "ExportError",
    "FieldError",
    "Gains",
    "GainsDocument",
    "GainsError",
    "IterationRecord",
    "Noise",
    "NoiseSpec",
    "Outcome",
    "Performance",
    "Plan",
    "PlotError",
    "Problem",
    "ProblemDocument",
    "ProblemError",
    "ProblemLimits",
    "RandomDelayFigures",
    "Rung",
    "SensorChange",
    "SimulationDocument",
    "SimulationResult",
    "StochasticLimits",
    "StochasticOptions",
    "StochasticResult",
    "StopReason",
    "StudyDocument",
    "Verification",
    "analyze",
    "apply_change",
    "candidate_changes",
    "compare",
    "comparison_plot",
    "consensus_weights",
    "convergence_plot",
    "critical_curve",
    "delay_figures",
    "design",
    "design_for_delays",
    "error_matrix",
    "error_plot",
    "gains_to_mat",
    "gains_to_npz",
    "information_floor_mse",
    "load_problem",
    "paper_document",
    "paper_problem",
    "parse_problem",
    "plan",
    "problem_to_document",
    "random_delay_figures",
    "ranking_plot",
    "refusals",
    "reweight",
    "simulate",
    "simulate_stochastic",
    "study",
    "verify",
]
