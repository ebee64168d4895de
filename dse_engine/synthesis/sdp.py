"""The semidefinite programs of Algorithm 1, eq. (iter_opt)–(iter_LMI).

Decision variables: Q, P (symmetric, N·n×N·n), the weights ϖ_ij of W on the
graph's support, L_i (n×p_i) and M_ij (n×n) per edge j → i. Constraints:

    [[−Q, Sᵀ], [S, −P]] ⪯ −margin·I,   S = W⊗A + LC − M̄,
    [[Q, I], [I, P]] ⪰ 0,   Q ⪰ margin·I,   W 1 = 1.

The start (pure feasibility) and every linearized step 𝒫_k (minimise
Tr(Q_k P) + Tr(P_k Q)) share the constraint expressions. Each step is a new
cvxpy problem with Q_k, P_k as constants: compiling Q_k, P_k as DPP Parameters
instead was measured slower (about 4.4 s against 3.1 s per step on the paper's
G_b) and used a third more memory, because the parametrised objective carries a
dense parameter tensor.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem

USABLE_STATUSES = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
INFEASIBLE_STATUSES = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
# SCS is a first-order method: tighter than its defaults, bounded in iterations; its answers are verified anyway.
SOLVER_SETTINGS = {"SCS": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 5_000}}


@dataclass(frozen=True)
class SolveReport:
    """What one SDP solve returned. ``status`` is cvxpy's, or ``"error"``."""

    status: str
    objective: float | None
    seconds: float
    error: str | None = None

    @property
    def usable(self) -> bool:
        return self.status in USABLE_STATUSES

    @property
    def infeasible(self) -> bool:
        return self.status in INFEASIBLE_STATUSES


def solve(program: cp.Problem, solver: str = "CLARABEL") -> SolveReport:
    """Solve with Clarabel (or ``solver``); solver trouble becomes a status, never an exception."""
    started = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate" is kept as the status optimal_inaccurate.
            warnings.simplefilter("ignore", UserWarning)
            program.solve(solver=solver, **SOLVER_SETTINGS.get(solver, {}))
    except cp.error.SolverError as error:
        return SolveReport("error", None, time.perf_counter() - started, solver_reason(error))
    seconds = time.perf_counter() - started
    objective = float(program.value) if program.status in USABLE_STATUSES else None
    return SolveReport(program.status, objective, seconds)


def solver_reason(error: Exception) -> str:
    """The solver's own reason, without cvxpy's advice to its programmer ("Try another solver, or solve
    with verbose=True"), which a user of dse cannot follow; dse says itself what it tried."""
    text = str(error)
    for advice in ("Try another solver", "try another solver", "Solve with verbose=True", "solve with verbose=True"):
        text = text.split(advice)[0]
    return text.strip().rstrip(".,;") or type(error).__name__


@dataclass(frozen=True)
class Iterate:
    """One point of Algorithm 1: the Lyapunov pair (Q, P) and the gains."""

    Q: Matrix
    P: Matrix
    gains: Gains


class CCLProgram:
    """The constraints of one problem, built once; each step adds its objective."""

    def __init__(self, problem: Problem):
        self.problem = problem
        n, N = problem.n_states, problem.n_nodes
        size = N * n
        margin = problem.options.margin
        self.Q = cp.Variable((size, size), symmetric=True, name="Q")
        self.P = cp.Variable((size, size), symmetric=True, name="P")
        self.weights = {(i, i): cp.Variable(name=f"w_{i}_{i}") for i in range(N)}
        for source, target in problem.edges:
            self.weights[(target, source)] = cp.Variable(name=f"w_{target}_{source}")
        self.L = [cp.Variable((n, c.shape[0]), name=f"L_{i}") if c.shape[0] else None for i, c in enumerate(problem.C)]
        self.M = [cp.Variable((n, n), name=f"M_{t}_{s}") for s, t in problem.edges]
        self.S = self._error_matrix()

        identity = np.eye(size)
        constraints = [
            cp.bmat([[-self.Q, self.S.T], [self.S, -self.P]]) << -margin * np.eye(2 * size),
            cp.bmat([[self.Q, identity], [identity, self.P]]) >> 0,
            self.Q >> margin * identity,
        ]
        constraints += [sum(self.weights[(i, j)] for j in (i, *problem.in_neighbours[i])) == 1 for i in range(N)]
        self._constraints = constraints
        self._start = cp.Problem(cp.Minimize(0), constraints)

    def _error_matrix(self) -> cp.Expression:
        """S block by block: S_ii = ϖ_ii A + L_i C_i − Σ_j M_ij, S_ij = ϖ_ij A + M_ij (edge j → i)."""
        problem = self.problem
        A, n, N = problem.A, problem.n_states, problem.n_nodes
        zero = np.zeros((n, n))
        edge_index = {(t, s): k for k, (s, t) in enumerate(problem.edges)}
        rows = []
        for i in range(N):
            row = []
            for j in range(N):
                if i == j:
                    block = self.weights[(i, i)] * A
                    if self.L[i] is not None:
                        block = block + self.L[i] @ problem.C[i]
                    for q in problem.in_neighbours[i]:
                        block = block - self.M[edge_index[(i, q)]]
                elif (i, j) in edge_index:
                    block = self.weights[(i, j)] * A + self.M[edge_index[(i, j)]]
                else:
                    block = zero
                row.append(block)
            rows.append(row)
        return cp.bmat(rows)

    def solve_start(self) -> SolveReport:
        """The LMI feasibility problem that gives Q_0, P_0 (Algorithm 1, line 2)."""
        return solve(self._start)

    def solve_step(self, Q_k: Matrix, P_k: Matrix) -> SolveReport:
        """𝒫_k: minimise Tr(Q_k P) + Tr(P_k Q) over the same constraints."""
        objective = cp.trace(((Q_k + Q_k.T) / 2) @ self.P) + cp.trace(((P_k + P_k.T) / 2) @ self.Q)
        return solve(cp.Problem(cp.Minimize(objective), self._constraints))

    def iterate(self) -> Iterate:
        """Q, P and the gains of the last usable solve."""
        return Iterate(Q=self.Q.value, P=self.P.value, gains=self.gains())

    def gains(self) -> Gains:
        """The gains of the last usable solve, with each W row made to sum to 1 exactly.

        The solver meets W 1 = 1 only to its tolerance; ϖ_ii absorbs the rest so
        that the stored gains satisfy the constraint in floating point.
        """
        problem = self.problem
        N, n = problem.n_nodes, problem.n_states
        W = np.zeros((N, N))
        for (i, j), weight in self.weights.items():
            if i != j:
                W[i, j] = float(weight.value)
        W[np.diag_indices(N)] = 1.0 - W.sum(axis=1)
        L = tuple(np.array(gain.value, dtype=float) if gain is not None else np.zeros((n, 0)) for gain in self.L)
        M = tuple(np.array(gain.value, dtype=float) for gain in self.M)
        return Gains(W=W, L=L, M=M)
