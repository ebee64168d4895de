"""dse_engine: distributed observer design for discrete-time LTI systems.

A pure numerical library (numpy, scipy, cvxpy, Clarabel, matplotlib): no web
framework and no database. Typical use::

    from dse_engine import paper_problem, analyze, design, simulate, error_plot, gains_to_mat
    problem = paper_problem("gb")
    analyze(problem).to_dict()
    result = design(problem)                  # Algorithm 1, verified
    simulation = simulate(problem, result.gains, steps=60)
    png = error_plot(simulation)              # like the paper's Fig. 3
    mat = gains_to_mat(problem, result.gains) # for MATLAB's load
"""

from dse_engine.algorithm import design
from dse_engine.analysis import Analysis, analyze
from dse_engine.document import ProblemDocument, load_problem, parse_problem, problem_to_document
from dse_engine.errors import FieldError, GainsError, ProblemError
from dse_engine.examples import paper_document, paper_problem
from dse_engine.exports import gains_to_mat, gains_to_npz
from dse_engine.gains import Gains, error_matrix
from dse_engine.plots import convergence_plot, error_plot
from dse_engine.problem import DesignOptions, Limits, Problem
from dse_engine.result import DesignResult, IterationRecord, Outcome, StopReason
from dse_engine.simulation import SimulationResult, simulate
from dse_engine.verification import Verification, verify
from dse_engine.weights import consensus_weights, reweight

__all__ = [
    "Analysis",
    "DesignOptions",
    "DesignResult",
    "FieldError",
    "Gains",
    "GainsError",
    "IterationRecord",
    "Limits",
    "Outcome",
    "Problem",
    "ProblemDocument",
    "ProblemError",
    "SimulationResult",
    "StopReason",
    "Verification",
    "analyze",
    "consensus_weights",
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
    "reweight",
    "simulate",
    "verify",
]
