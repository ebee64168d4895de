"""A plain, faithful Algorithm 1: the yardstick the project is measured against.

Eq. (iter_opt)–(iter_LMI) written directly in cvxpy and solved by Clarabel at
its default settings; the problem is rebuilt for every iteration, the start is
the feasibility LMI, and the early stop checks the NMI with Q_k, as in the
paper. Only the final gains go through the project's independent check.
Not used by the service; run through ``design_benchmark.py``.
"""

from __future__ import annotations

import time
import warnings

import cvxpy as cp
import numpy as np

from dse_engine import Gains, Problem, verify


def _variables(problem: Problem):
    n, N = problem.n_states, problem.n_nodes
    size = N * n
    Q = cp.Variable((size, size), symmetric=True)
    P = cp.Variable((size, size), symmetric=True)
    w = {(i, i): cp.Variable() for i in range(N)}
    for s, t in problem.edges:
        w[(t, s)] = cp.Variable()
    L = [cp.Variable((n, c.shape[0])) for c in problem.C]
    M = {(t, s): cp.Variable((n, n)) for s, t in problem.edges}
    blocks = []
    for i in range(N):
        row = []
        for j in range(N):
            if i == j:
                block = w[(i, i)] * problem.A + L[i] @ problem.C[i]
                for q in problem.in_neighbours[i]:
                    block = block - M[(i, q)]
            elif (i, j) in M:
                block = w[(i, j)] * problem.A + M[(i, j)]
            else:
                block = np.zeros((n, n))
            row.append(block)
        blocks.append(row)
    S = cp.bmat(blocks)
    identity = np.eye(size)
    margin = problem.options.margin
    constraints = [
        cp.bmat([[-Q, S.T], [S, -P]]) << -margin * np.eye(2 * size),
        cp.bmat([[Q, identity], [identity, P]]) >> 0,
        Q >> margin * identity,
    ] + [sum(w[(i, j)] for j in (i, *problem.in_neighbours[i])) == 1 for i in range(N)]
    return Q, P, S, w, L, M, constraints


def _gains(problem: Problem, w, L, M) -> Gains:
    N = problem.n_nodes
    W = np.zeros((N, N))
    for (i, j), weight in w.items():
        if i != j:
            W[i, j] = float(weight.value)
    W[np.diag_indices(N)] = 1.0 - W.sum(axis=1)  # rows sum to 1 exactly, as the constraint says
    return Gains(
        W=W,
        L=tuple(np.asarray(gain.value) for gain in L),
        M=tuple(np.asarray(M[(t, s)].value) for s, t in problem.edges),
    )


def reference_design(problem: Problem, max_iterations: int = 100, tolerance: float = 1e-6) -> dict:
    """Run the plain Algorithm 1; returns outcome, iterations, SDP solve times and ρ."""
    started = time.perf_counter()
    solve_seconds = []

    def solve(objective, constraints) -> str:
        program = cp.Problem(cp.Minimize(objective), constraints)
        tick = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                program.solve(solver=cp.CLARABEL)
        except cp.error.SolverError:
            return "error"
        finally:
            solve_seconds.append(time.perf_counter() - tick)
        return program.status

    Q, P, S, w, L, M, constraints = _variables(problem)
    status = solve(0, constraints)
    if status not in ("optimal", "optimal_inaccurate"):
        return {
            "outcome": "lmi_infeasible" if "infeasible" in status else "solver_failed",
            "iterations": 0,
            "solve_seconds": solve_seconds,
            "seconds": time.perf_counter() - started,
            "spectral_radius": None,
        }
    Q_k, P_k = Q.value, P.value
    k, outcome = 0, "not_found"
    while np.linalg.norm(Q_k @ P_k - np.eye(Q_k.shape[0]), 2) > tolerance and k < max_iterations:
        Q, P, S, w, L, M, constraints = _variables(problem)  # rebuilt every time: the plain way
        status = solve(cp.trace(Q_k @ P) + cp.trace(P_k @ Q), constraints)
        if status not in ("optimal", "optimal_inaccurate"):
            outcome = "solver_failed"
            break
        k += 1
        Q_k, P_k, S_k = Q.value, P.value, S.value
        if np.linalg.eigvalsh(S_k.T @ Q_k @ S_k - Q_k)[-1] < 0:
            break
    rho = None
    if outcome != "solver_failed":
        verification = verify(problem, _gains(problem, w, L, M))
        rho = verification.spectral_radius
        outcome = "feasible" if verification.passed else "not_found"
    return {
        "outcome": outcome,
        "iterations": k,
        "solve_seconds": solve_seconds,
        "seconds": time.perf_counter() - started,
        "spectral_radius": rho,
    }
