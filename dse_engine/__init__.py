"""dse_engine: distributed observer design for discrete-time LTI systems.

A pure numerical library (numpy, scipy, cvxpy, Clarabel, matplotlib): no web
framework and no database. Typical use::

    from dse_engine import paper_problem, analyze, design, simulate, error_plot, gains_to_mat
    problem = paper_problem("gb")
    analyze(problem).to_dict()
    result = design(problem)                  # Algorithm 1, verified
    simulation = simulate(problem, result.gains, steps=60)
    png = error_plot(simulation)              # like the paper's Fig. 3
    noise = {"process": 0.01, "measurement": 0.1}
    noisy = simulate_stochastic(problem, result.gains, 1000, StochasticOptions(noise=noise, runs=100))
    comparison = compare(problem, {"design": result.gains}, ComparisonOptions(noise=noise))
    mat = gains_to_mat(problem, result.gains) # for MATLAB's load
    advice = study(problem, ["remove_edge"])  # which edges are essential
"""

from dse_engine.algorithm import design
from dse_engine.analysis import Analysis, AnalysisReport, analyze
from dse_engine.baselines import ComparisonOptions, ComparisonResult, compare
from dse_engine.changes import EdgeChange, SensorChange, apply_change, candidate_changes
from dse_engine.document import ProblemDocument, load_problem, parse_problem, problem_to_document
from dse_engine.errors import DseError, ExportError, FieldError, GainsError, PlotError, ProblemError
from dse_engine.examples import paper_document, paper_problem
from dse_engine.exports import gains_to_mat, gains_to_npz
from dse_engine.gains import Gains, GainsDocument, error_matrix
from dse_engine.noise import Noise, NoiseSpec
from dse_engine.plots import comparison_plot, convergence_plot, error_plot, ranking_plot
from dse_engine.problem import DesignOptions, Limits, Problem
from dse_engine.quality import Certificate, Performance
from dse_engine.result import DesignResult, IterationRecord, Outcome, StopReason
from dse_engine.simulation import SimulationDocument, SimulationResult, simulate
from dse_engine.stochastic import StochasticLimits, StochasticOptions, StochasticResult, simulate_stochastic
from dse_engine.studies import CandidateResult, StudyDocument, study
from dse_engine.verification import Verification, verify

__all__ = [
    "Analysis",
    "AnalysisReport",
    "CandidateResult",
    "Certificate",
    "ComparisonOptions",
    "ComparisonResult",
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
    "Limits",
    "Noise",
    "NoiseSpec",
    "Outcome",
    "Performance",
    "PlotError",
    "Problem",
    "ProblemDocument",
    "ProblemError",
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
    "convergence_plot",
    "design",
    "error_matrix",
    "error_plot",
    "gains_to_mat",
    "gains_to_npz",
    "load_problem",
    "paper_document",
    "paper_problem",
    "parse_problem",
    "problem_to_document",
    "ranking_plot",
    "simulate",
    "simulate_stochastic",
    "study",
    "verify",
]
