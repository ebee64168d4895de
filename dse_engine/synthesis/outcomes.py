"""How a design can end, and why Algorithm 1 stopped: plain enums, so that the command line offers them
without loading the numerics."""

from enum import StrEnum


class Outcome(StrEnum):
    FEASIBLE = "feasible"  # gains found and independently verified
    NOT_FOUND = "not_found"  # Algorithm 1 ran to its end without verified gains
    LMI_INFEASIBLE = "lmi_infeasible"  # the starting LMI (iter_LMI) has no solution
    SOLVER_FAILED = "solver_failed"  # the conic solver failed; ``message`` says how
    NOT_DETECTABLE = "not_detectable"  # no observer of eq. (observer) can exist
    CANCELLED = "cancelled"  # the caller asked to stop


class StopReason(StrEnum):
    TOLERANCE = "tolerance"  # ‖Q_k P_k − I‖ < tolerance
    NMI = "nmi"  # the nonlinear matrix inequality (nonlinearMI) holds with Q_k
    MAX_ITERATIONS = "max_iterations"


__all__ = ["Outcome", "StopReason"]
