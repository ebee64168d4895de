"""The decay-rate program: the block-diagonal LMI with a rate λ, and bisection on λ.

With Q = diag(Q_i), G_i = Q_i L_i and H_ij = Q_i Z_ij (see
:mod:`dse_engine.synthesis.block_diagonal`), SᵀQS ⪯ λ²Q holds iff

    [[λ²Q, (QS)ᵀ], [QS, Q]] ⪰ margin·I,   Q_i ⪰ I,

which is an SDP for fixed λ and a generalized eigenvalue problem in λ: the
feasible set shrinks as λ falls, so the smallest feasible λ is found by
bisection. λ² is a cvxpy Parameter, so the program is compiled once and every
bisection step only re-solves it. Each feasible step also hands back a Q whose
own rate (the smallest λ' with SᵀQS ⪯ λ'²Q, recomputed from Q and the gains)
is usually below the λ asked for, which tightens the bracket for free.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from scipy.linalg import block_diag

from dse_engine.checks.verification import ErrorDynamics, GainsCheck, error_dynamics, verify_gains
from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.sdp import Iterate, SolveReport, solve


@dataclass(frozen=True)
class Attempt:
    """One way of posing the rate program: the solver, the strictness margin, the rate asked for."""

    solver: str = "CLARABEL"
    margin_scale: float = 1.0  # × options.margin
    rate: float = 1.0

    @property
    def name(self) -> str:
        return f"{self.solver.lower()} λ={self.rate:g} margin×{self.margin_scale:g}"


class ScaledBlocks:
    """The variables Q̃_i, G̃_i, H̃_ij of a block-diagonal program in scaled coordinates.

    Scaling: S is linear in (A, L, M) with W = I, so S/s is the error matrix of
    A/s, and a per-node change of coordinates e_i → T_i e_i maps S to T S T⁻¹
    without leaving the structure (S_ij for j ≠ i stays free). Programs are
    posed for S̃ = T S T⁻¹/s with Q = Tᵀ Q̃ T. s = ρ(A) puts the plant's fastest
    mode at 1 (the paper's A has an eigenvalue of 10); T_i = Q_i^{1/2} from an
    earlier solution makes the wanted Q̃ close to I where Q itself needs a
    condition number like |λ|^{2(N−1)} (a fast mode seen by one node of a ring).
    """

    def __init__(self, problem: Problem, scalings: list[Matrix] | None = None):
        self.problem = problem
        n, N = problem.n_states, problem.n_nodes
        self.scale = max(1.0, float(np.max(np.abs(np.linalg.eigvals(problem.A)))))
        self.T = scalings or [np.eye(n)] * N
        self.T_inv = [np.linalg.inv(t) for t in self.T]
        self.Q_blocks = [cp.Variable((n, n), symmetric=True, name=f"Q_{i}") for i in range(N)]
        self.G = [cp.Variable((n, c.shape[0]), name=f"G_{i}") if c.shape[0] else None for i, c in enumerate(problem.C)]
        self.H = [cp.Variable((n, n), name=f"H_{t}_{s}") for s, t in problem.edges]

    def Q(self) -> cp.Expression:
        n, N = self.problem.n_states, self.problem.n_nodes
        return cp.bmat([[self.Q_blocks[i] if i == j else np.zeros((n, n)) for j in range(N)] for i in range(N)])

    def QS(self) -> cp.Expression:
        """Q̃S̃ block by block, linear in (Q̃_i, G̃_i, H̃_ij).

        S̃_ii = Ã_i + L̃_iC̃_i − Σ_j Z̃_ij T_jT_i⁻¹ and S̃_ij = Z̃_ij, with Ã_i = T_iAT_i⁻¹/s,
        C̃_i = C_iT_i⁻¹, L̃_i = T_iL_i/s, Z̃_ij = T_iZ_ijT_j⁻¹/s; G̃_i = Q̃_iL̃_i, H̃_ij = Q̃_iZ̃_ij.
        """
        problem, T, T_inv = self.problem, self.T, self.T_inv
        n, N = problem.n_states, problem.n_nodes
        edge_index = {(t, s): k for k, (s, t) in enumerate(problem.edges)}
        rows = []
        for i in range(N):
            row = []
            for j in range(N):
                if i == j:
                    block = self.Q_blocks[i] @ (T[i] @ problem.A @ T_inv[i] / self.scale)
                    if self.G[i] is not None:
                        block = block + self.G[i] @ (problem.C[i] @ T_inv[i])
                    for q in problem.in_neighbours[i]:
                        block = block - self.H[edge_index[(i, q)]] @ (T[q] @ T_inv[i])
                elif (i, j) in edge_index:
                    block = self.H[edge_index[(i, j)]]
                else:
                    block = np.zeros((n, n))
                row.append(block)
            rows.append(row)
        return cp.bmat(rows)

    def condition(self) -> float:
        """The largest condition number of a solved Q̃_i: when large, these coordinates are worn out."""
        return max(float(np.linalg.cond(block.value)) for block in self.Q_blocks)

    def iterate(self) -> Iterate:
        """Q = diag(T_iᵀQ̃_iT_i), P = Q⁻¹ and the gains L_i = sT_i⁻¹Q̃_i⁻¹G̃_i, M_ij = sT_i⁻¹Q̃_i⁻¹H̃_ijT_j, W = I."""
        problem, T, T_inv, s = self.problem, self.T, self.T_inv, self.scale
        n = problem.n_states
        scaled = [(block.value + block.value.T) / 2 for block in self.Q_blocks]
        blocks = [T[i].T @ scaled[i] @ T[i] for i in range(problem.n_nodes)]
        blocks = [(block + block.T) / 2 for block in blocks]
        L = tuple(
            s * T_inv[i] @ np.linalg.solve(scaled[i], self.G[i].value) if self.G[i] is not None else np.zeros((n, 0))
            for i in range(problem.n_nodes)
        )
        M = tuple(
            s * T_inv[t] @ np.linalg.solve(scaled[t], gain.value) @ T[j]
            for (j, t), gain in zip(problem.edges, self.H, strict=True)
        )
        return Iterate(
            Q=block_diag(*blocks),
            P=block_diag(*(np.linalg.inv(block) for block in blocks)),
            gains=Gains(W=np.eye(problem.n_nodes), L=L, M=M),
        )


class RateProgram:
    """[[λ²Q̃, (Q̃S̃)ᵀ], [Q̃S̃, Q̃]] ⪰ margin·I, Q̃_i ⪰ I, with (λ/s)² and the margin as Parameters.

    The Parameters let every bisection step re-solve the program compiled once.
    """

    def __init__(self, problem: Problem, scalings: list[Matrix] | None = None):
        self.problem = problem
        self.blocks = ScaledBlocks(problem, scalings)
        size = 2 * problem.stacked_states
        self.rate_squared = cp.Parameter(nonneg=True, value=1.0, name="rate_squared")
        self.margin = cp.Parameter(nonneg=True, value=problem.options.margin, name="margin")
        Q, QS = self.blocks.Q(), self.blocks.QS()
        lmi = cp.bmat([[self.rate_squared * Q, QS.T], [QS, Q]])
        constraints = [lmi - self.margin * np.eye(size) >> 0]
        constraints += [block >> np.eye(problem.n_states) for block in self.blocks.Q_blocks]
        # Σ tr Q̃_i keeps Q̃ well conditioned (its scale is otherwise free).
        objective = cp.Minimize(sum(cp.trace(block) for block in self.blocks.Q_blocks))
        self._program = cp.Problem(objective, constraints)

    def solve(self, attempt: Attempt) -> SolveReport:
        self.rate_squared.value = (attempt.rate / self.blocks.scale) ** 2
        self.margin.value = self.problem.options.margin * attempt.margin_scale
        return solve(self._program, attempt.solver)

    def iterate(self) -> Iterate:
        return self.blocks.iterate()


def node_scalings(Q: Matrix, problem: Problem) -> list[Matrix]:
    """T_i with T_iᵀT_i = Q_i (Cholesky), normalised by the smallest so that every T_i ⪰ I."""
    n = problem.n_states
    blocks = [(Q[i * n : (i + 1) * n, i * n : (i + 1) * n]) for i in range(problem.n_nodes)]
    smallest = min(float(np.linalg.eigvalsh((b + b.T) / 2)[0]) for b in blocks)
    return [np.linalg.cholesky((b + b.T) / (2 * smallest)).T for b in blocks]


def certified_rate(S: Matrix, Q: Matrix) -> float | None:
    """The smallest λ with SᵀQS ⪯ λ²Q, i.e. ‖R S R⁻¹‖₂ for Q = RᵀR; None when Q is not positive definite.

    Recomputed from the matrices alone, so it never trusts a solver's λ.
    """
    Q = (Q + Q.T) / 2
    try:
        R = np.linalg.cholesky(Q).T  # Q = RᵀR
    except np.linalg.LinAlgError:
        return None
    similar = R @ np.linalg.solve(R.T, S.T).T  # R S R⁻¹ without forming R⁻¹
    rate = float(np.linalg.norm(similar, 2))
    # ‖·‖₂ of the computed product carries relative rounding of order n·ε·κ(R); stay above it.
    condition = float(np.linalg.cond(R))
    return rate * (1.0 + 100.0 * S.shape[0] * np.finfo(float).eps * condition)


@dataclass(frozen=True)
class RateStep:
    """One solve of the rate program: what was asked, what came back, what the returned Q proves."""

    attempt: Attempt
    report: SolveReport
    point: Iterate | None  # None unless the solve was usable
    certified: float | None  # certified_rate of the point's S and Q, recomputed; None if it does not hold
    dynamics: ErrorDynamics | None = None  # S and ρ(S) of the point's gains


class RateSearch:
    """Solves the rate program at chosen λ, keeping the best certified point and well-scaled coordinates.

    ``on_step`` sees every solve, failed ones included, so that each is a history row.
    """

    CONDITION_LIMIT = 1e4  # rescale the coordinates once the scaled Q̃ is worse conditioned than this

    def __init__(self, problem: Problem, on_step: Callable[[str, RateStep, float], None], stop: Callable[[], bool]):
        self.problem = problem
        self.on_step = on_step
        self.stop = stop
        self.program: RateProgram | None = None
        self.best: RateStep | None = None
        self.steps: list[RateStep] = []
        self._checks: dict[int, GainsCheck] = {}  # by id of a step in self.steps: each is verified once

    def try_rate(self, attempt: Attempt, label: str, rescale: bool = False) -> RateStep:
        """Solve at ``attempt``; ``rescale`` forces coordinates from the best Q found so far."""
        started = time.perf_counter()
        if self.program is None or (rescale and self.best is not None):
            scalings = node_scalings(self.best.point.Q, self.problem) if self.best is not None else None
            self.program = RateProgram(self.problem, scalings)
        report = self.program.solve(attempt)
        point = certified = dynamics = None
        if report.usable:
            point = self.program.iterate()
            dynamics = error_dynamics(self.problem, point.gains)
            certified = certified_rate(dynamics.S, point.Q)
            if self.program.blocks.condition() > self.CONDITION_LIMIT:
                self.program = None  # rebuilt in the coordinates of this Q at the next step
        step = RateStep(attempt, report, point, certified, dynamics)
        self.steps.append(step)
        if certified is not None and (self.best is None or certified < self.best.certified):
            self.best = step
        elif not report.usable and self.best is not None:
            self.program = None  # a failure in these coordinates: retry in those of the best Q
        self.on_step(label, step, started)
        return step

    def descend(self, target: float, ceiling: float, ratio: float = 1.5) -> RateStep | None:
        """Continuation from ``ceiling`` (feasible with zero gains) down to ``target``, λ falling by ``ratio``.

        At a large λ the wanted Q is well conditioned; each certified step
        rescales the coordinates, so the next, smaller λ starts near Q̃ = I.
        A failed step is retried with half the log-step, at most four times.
        """
        current = ceiling
        halvings = 0
        while (self.best is None or self.best.certified > target) and not self.stop():
            base = self.best.certified if self.best is not None else current
            step_ratio = ratio ** (0.5**halvings)
            rate = max(target, base / step_ratio)
            step = self.try_rate(Attempt(rate=rate), "continuation")
            if step.certified is not None and step.certified <= rate * (1 + 1e-6):
                halvings = 0
                continue
            halvings += 1
            if halvings > 4:
                break
            current = base
        return self.best if self.best is not None and self.best.certified <= target else None

    def bisect(self, floor: float, tolerance: float, max_steps: int) -> None:
        """Lower the best certified λ by bisection on [floor, best] until the bracket is within ``tolerance``·best.

        A midpoint whose solve does not improve the certificate raises the floor. A numerical failure is retried
        once in the best Q's coordinates and then also counts as the floor;
        two failing midpoints in a row end the search (near the boundary of
        the feasible set the wanted Q̃ degenerates, and more solves rarely help).
        """
        low, failures = floor, 0
        for _ in range(max_steps):
            if self.best is None or self.best.certified - low <= tolerance * self.best.certified or self.stop():
                return
            incumbent = self.best.certified
            rate = (low + incumbent) / 2
            step = self.try_rate(Attempt(rate=rate), "bisection")
            if not step.report.usable and not step.report.infeasible and not self.stop():
                step = self.try_rate(Attempt(rate=rate), "bisection retry")
            # Success is a better certificate, even one a little above λ (an inaccurate solve): raising the
            # floor to λ then would close the bracket on a rate that is in fact feasible.
            if step.certified is not None and step.certified < incumbent * (1 - 1e-3):
                failures = 0
                continue
            low = rate
            failures = 0 if step.report.infeasible or step.report.usable else failures + 1
            if failures >= 2:
                return

    def check(self, step: RateStep) -> GainsCheck:
        """The verification of a usable step's gains (at plain stability), computed once per step."""
        if id(step) not in self._checks:
            self._checks[id(step)] = verify_gains(self.problem, step.dynamics)
        return self._checks[id(step)]

    def best_verified(self, at_most: float = np.inf) -> RateStep | None:
        """The step with the smallest certified rate ≤ ``at_most`` whose gains pass verify(), or None.

        Steps are verified lazily, best first, and each at most once (:meth:`check`): verify() solves a
        Stein equation of size N·n_x.
        """
        certified = sorted(
            (s for s in self.steps if s.certified is not None and s.certified <= at_most), key=lambda s: s.certified
        )
        return next((s for s in certified if self.check(s).passed), None)
