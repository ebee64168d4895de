"""The rung actions of ``min_variance``: the min-variance SDPs and the descent on the exact MSE.

The min-variance SDP (retried rescaled, then with SCS where the plan has no descent) gives a candidate; of its
design and the robust start's, the lower exact MSE is kept: with Q spanning many decades (the paper's G_a: 1 to
10⁹) the gains recovered from the SDP can be less accurate than the bound it proves, and the choice rests on
exact figures only. Where the plan has it, a descent on the exact MSE from the kept design follows, whose gains
replace it if they pass the independent verification and lower the exact MSE; their certificate is a full Q
certifying an MSE bound where one is found, else the verification's own Lyapunov matrix. With lost messages
the exact figure is the lossy MSE; under bursty loss the descent is on the exact MSE of the Markov jump error
system (:mod:`dse_engine.synthesis.markov_descent`), judged the same way.
"""

from __future__ import annotations

import numpy as np

from dse_engine.checks.loss import certified_mean_square_rate, mean_square_refusal
from dse_engine.checks.verification import GainsCheck, certified_rate, error_dynamics, verify_gains
from dse_engine.model.gains import Gains
from dse_engine.synthesis.block_program import BlockProgram
from dse_engine.synthesis.ladder import COARSE_FROM, DESCENT_RADII, Program, Rung
from dse_engine.synthesis.markov_descent import descend_markov_mse
from dse_engine.synthesis.rate import node_scalings
from dse_engine.synthesis.run import DesignRun, Step
from dse_engine.synthesis.solver import Iterate, SolveReport
from dse_engine.synthesis.state import DesignState, Kept
from dse_engine.synthesis.variance_descent import certify, descent_limit, minimise_mse

DESCENT_GAIN = 1e-6  # relative MSE decrease below which the SDP's design (and its certificate) is kept

DESCENT_NOTE = "BFGS on the exact MSE without an SDP, its objective the exact MSE of the descended gains"


def min_variance_sdp(state: DesignState, rung: Rung) -> None:
    """One min-variance SDP (the rung's solver, rescaled by the start's Q if it says so); a verified design of
    lower exact MSE than the kept one replaces it."""
    if state.stopped():
        return
    problem, settings = state.problem, rung.settings
    scalings = node_scalings(state.start.point.Q, problem) if settings["rescaled"] else None
    program = BlockProgram(problem, "min_variance", scalings=scalings, plant_scaled=True, rate=problem.options.rate)
    report = program.solve(solver=settings["solver"], max_iterations=settings["max_iterations"])
    point = program.iterate() if report.usable else None
    check = verify_gains(problem, point.gains) if point is not None else None
    state.run.record(Step.solved(rung.program, report, point, check.dynamics if check else None))
    if check is not None and check.passed and _meets_rate(problem, point, check):
        state.min_variance_found = True
        if _exact_mse(state, check) < _exact_mse(state, state.kept.check):  # a tie keeps the start's
            state.kept = Kept(point, "from the min-variance SDP", "block_diagonal", check)


def mse_descent(state: DesignState, rung: Rung) -> None:
    """The exact MSE descended from the kept gains (the rung's budget); the descended gains replace them if they
    pass the independent verification and lower the exact MSE (with options.rate, if a full Q certifies it)."""
    kept = state.kept
    radii = DESCENT_RADII if state.problem.options.rate is None else DESCENT_RADII[:1]
    for radius in radii:  # the next only if the gains under this one fail the verification
        descended, verified = _descended_design(state.run, rung, kept.check, _exact_mse(state, kept.check), radius)
        if verified:
            break
    if descended is not None:
        point, check = descended
        state.kept = Kept(point, kept.how + ", then descended (BFGS on the exact MSE)", "full", check)


def _descended_design(
    run: DesignRun, rung: Rung, check: GainsCheck, before: float, radius: float
) -> tuple[tuple[Iterate, GainsCheck] | None, bool]:
    """The gains of a descent on the exact MSE from those ``check`` verified (whose exact MSE is ``before``) and
    their verification, with a full Q: :func:`certify`'s, else (without options.rate) the verification's own Stein
    solution X − SᵀXS = I, the Lyapunov matrix the independent check proved stability with. None unless they
    verify, lower the exact MSE by more than :data:`DESCENT_GAIN` and (with options.rate) a Q certifies it; and whether
    the descended gains passed the verification. The descent keeps ρ(S) < :func:`descent_limit` at ``radius``."""
    problem, rate, settings = run.problem, run.problem.options.rate, rung.settings
    found = minimise_mse(
        problem,
        check.dynamics.gains,
        limit=descent_limit(problem, check.dynamics.gains, rate, radius),
        iterations=settings["iterations"],
        evaluations=settings["evaluations"],
        tolerance=settings["tolerance"],
        stop=run.stop_requested,
    )
    return _judged(run, found.gains, before, f"{DESCENT_NOTE}: {found.describe()}")


def markov_descent(state: DesignState, rung: Rung) -> None:
    """Bursty loss: the exact MSE of the Markov jump error system descended from the kept gains (the rung's
    budget); the descended gains replace them if they verify, are mean-square stable by the exact Markov test and
    lower that MSE. Their certificate is the verification's Stein solution (no program certifies the Markov
    system: the result's mean-square bounds are null under bursty loss, whatever the design)."""
    if state.stopped():
        return
    run, kept, settings = state.run, state.kept, rung.settings
    start = kept.check.dynamics.gains
    found = descend_markov_mse(
        run.problem,
        start,
        limit=descent_limit(run.problem, start),
        iterations=settings["iterations"],
        evaluations=settings["evaluations"],
        tolerance=settings["tolerance"],
        stop=run.stop_requested,
    )
    descended, _ = _judged(run, found.gains, _exact_mse(state, kept.check), f"{MARKOV_NOTE}: {found.describe()}")
    if descended is not None:
        point, check = descended
        reached = "to a local optimum of" if found.converged else "by"
        how = f"{kept.how}, then descended {reached} BFGS on the exact bursty MSE ({found.summary()})"
        state.kept = Kept(point, how, "full", check)


MARKOV_NOTE = "BFGS on the exact MSE of the Markov jump error system (bursty loss), its objective that of the gains"


def _judged(run: DesignRun, gains: Gains, before: float, note: str) -> tuple[tuple[Iterate, GainsCheck] | None, bool]:
    """Descended ``gains`` judged by the exact figures alone and recorded with ``note``: their point and
    verification if they verify (with lost messages, are mean-square stable by the exact test), lower the exact
    MSE ``before`` by more than :data:`DESCENT_GAIN` and (with options.rate) a full Q certifies it; and whether
    they passed the verification. Their Q is :func:`certify`'s, else (without options.rate) the verification's own
    Stein solution X − SᵀXS = I, the Lyapunov matrix the independent check proved stability with."""
    problem, rate = run.problem, run.problem.options.rate
    dynamics = error_dynamics(problem, gains)
    descended = verify_gains(problem, dynamics)
    lossy = mean_square_refusal(problem, dynamics) if descended.passed else None
    after = exact_mse(run, descended)
    lower = after < before * (1 - DESCENT_GAIN)
    Q = None
    if descended.passed and lossy is None and lower and dynamics.spectral_radius < (rate or 1.0):
        # above COARSE_FROM without a rate, or under loss (Q certifies nothing of the lossy system), the
        # verification's X at once: certify()'s search solves five more
        large = rate is None and (problem.stacked_states > COARSE_FROM or problem.loses_messages)
        Q = descended.stein if large else certify(problem, dynamics, rate, descended.stein)
        if Q is None and rate is None:
            Q = descended.stein  # passed the independent check: a Lyapunov matrix of S
    point = Iterate(Q=Q, P=np.linalg.inv(Q), gains=gains) if Q is not None else None
    # the row's objective is the exact MSE of the descended gains, the figure the descent minimises
    objective = after if np.isfinite(after) else None
    if point is not None:
        note += "; kept"
    elif not descended.passed:
        note += "; not kept: they fail the independent verification (" + "; ".join(descended.verification.reasons) + ")"
    elif lossy is not None:
        note += f"; not kept: {lossy}"
    elif not lower:
        note += f"; not kept: the exact MSE is not lower by more than {DESCENT_GAIN:g} (relative)"
    else:
        note += f"; not kept: no full Q certifies the rate {rate:g}"
    report = SolveReport("certified" if point is not None else "uncertified", objective, 0.0)
    run.record(Step(Program.MIN_VARIANCE_DESCENT, report, objective, point, dynamics, gains, note=note))
    return ((point, descended) if point is not None else None), descended.passed


def _exact_mse(state: DesignState, check: GainsCheck) -> float:
    """:func:`exact_mse` of a check, computed once per run."""
    if id(check) not in state.mse:
        state.mse[id(check)] = exact_mse(state.run, check)
    return state.mse[id(check)]


def exact_mse(run: DesignRun, check: GainsCheck) -> float:
    """tr Σ_e of the gains ``check`` verified, from their Evaluation; with lost messages the exact lossy MSE."""
    dynamics = check.dynamics
    if run.problem.loses_messages:
        mse, _ = dynamics.lossy_mse()
        return float(np.sum(mse)) if mse is not None else np.inf
    covariance = dynamics.covariance()
    return float(np.trace(covariance)) if covariance is not None else np.inf


def _meets_rate(problem, point: Iterate, check: GainsCheck) -> bool:
    """Whether the point's own Q certifies options.rate (always true without one) and, with lost messages, its
    gains are mean-square stable at options.link_loss by the exact test; ``check`` is of its gains."""
    if problem.loses_messages:
        if mean_square_refusal(problem, check.dynamics) is not None:
            return False
        rate = certified_mean_square_rate(problem, check.dynamics, point.Q)
        return problem.options.rate is None or (rate is not None and rate <= problem.options.rate)
    if problem.options.rate is None:
        return True
    rate = certified_rate(check.S, point.Q)
    return rate is not None and rate <= problem.options.rate
