"""Algorithm 1 of the paper: cone complementarity linearization for Theorem 1, as two rung actions.

1. Start from a point (Q_0, P_0) of the feasible set 𝓕 of (iter_LMI) (:func:`lmi_start`).
2. While ‖Q_k P_k − I‖ > ε_tol: solve 𝒫_k (iter_opt), k ← k+1, and stop early
   once the NMI (nonlinearMI) holds, i.e. Q_k ≻ 0 and S_kᵀ Q_k S_k − Q_k ≺ 0 (:func:`ccl`).

The paper starts from any solution of the LMI (``options.start = "lmi"``). By
default the start is the block-diagonal complementary point when one exists
(the robust start, :mod:`dse_engine.synthesis.robust_start`, and
:mod:`dse_engine.synthesis.blocks`): it lies in 𝓕 with P_0 = Q_0⁻¹, so by
Lemma 1(3) it is a point the iteration converges to, and the loop ends at once.

Whatever stops the loop, the outcome is ``feasible`` only if the final gains
pass :func:`dse_engine.checks.verification.verify`, which looks at the gains alone.
"""

from __future__ import annotations

from dse_engine.checks.verification import verify
from dse_engine.synthesis.ccl import CCLProgram
from dse_engine.synthesis.ladder import ROBUST_START, Program, Rung
from dse_engine.synthesis.result import Outcome, StopReason
from dse_engine.synthesis.robust_start import PLAIN_HOW, outcome
from dse_engine.synthesis.run import Step, complementarity_gap, nmi_holds
from dse_engine.synthesis.solver import SolveReport
from dse_engine.synthesis.state import DesignState, Kept


def lmi_start(state: DesignState, rung: Rung) -> None:
    """Solve the starting LMI (iter_LMI) for (Q_0, P_0); the full-Q program is built only here, where the LMI
    start needs it: compiling it is the most expensive step for large networks."""
    run = state.run
    if state.plan.programs_of(rung.stage, ROBUST_START):  # the robust start ran and found no verified point
        state.note = f" (no block-diagonal start: {outcome(state).message})"
    run.start = "lmi"
    program = CCLProgram(run.problem)
    report = program.solve_start()
    if not report.usable:
        if report.infeasible:
            message = f"The starting LMI (iter_LMI) is infeasible: Algorithm 1 cannot start{state.note}."
            state.answer = run.end(Outcome.LMI_INFEASIBLE, message)
        else:
            state.answer = run.end(Outcome.SOLVER_FAILED, _failure("the starting LMI", report) + state.note)
        return
    state.lmi = program
    point = program.iterate()
    run.record(Step(Program.LMI_START, report, None, point))  # a feasibility LMI: no objective
    state.kept = Kept(point, "", "full", None)


def ccl(state: DesignState, rung: Rung) -> None:
    """The CCL steps from the start (the LMI's, or the block-diagonal complementary point)."""
    run, problem, options = state.run, state.problem, state.problem.options
    program, start = state.lmi, state.kept
    if program is None:  # the robust start's verified point: P_0 = Q_0⁻¹
        run.start = "block_diagonal"
        state.note = "" if start.how == PLAIN_HOW else f" ({start.how})"
    point, note = start.point, state.note
    k = 0
    while complementarity_gap(point.Q, point.P) > options.tolerance:
        if k >= options.max_iterations:
            run.stop_reason = StopReason.MAX_ITERATIONS
            break
        if state.stopped():
            return
        program = program or CCLProgram(problem)
        report = program.solve_step(point.Q, point.P)
        if not report.usable:
            # Report how far the last iterate the solver did return got.
            last = verify(problem, point.gains)
            state.answer = run.end(Outcome.SOLVER_FAILED, _failure(f"SDP 𝒫_{k}", report) + note, last)
            return
        k += 1
        run.iterations = k
        point = program.iterate()
        dynamics = run.record(Step.solved(Program.CCL, report, point))
        if nmi_holds(dynamics.S, point.Q):
            run.stop_reason = StopReason.NMI
            break
    else:
        run.stop_reason = StopReason.TOLERANCE
    begun = run.start.replace("_", "-")
    if k == 0 and run.stop_reason is StopReason.TOLERANCE:
        how = f"at the {begun} start, already complementary (‖Q_0 P_0 − I‖ < tolerance; no CCL iteration needed)"
    else:
        how = f"after {k} CCL iteration(s) from the {begun} start, stopped by {run.stop_reason.value}"
    check = start.check if k == 0 else None  # the start's gains are final: already verified
    state.kept = Kept(point, how + note, "block_diagonal" if program is None else "full", check)


def _failure(what: str, report: SolveReport) -> str:
    """What failed, the solver's reason, and what the user can change (the history lists what dse tried)."""
    detail = f" ({report.error})" if report.error else ""
    return (
        f"The solver (Clarabel) failed on {what} with status '{report.status}'{detail}. dse tried the formulations"
        " listed in the history; you can try the other options.start, scale A and C to moderate magnitudes, or"
        " strengthen sensing or connectivity so that the problem is better conditioned"
    )
