"""Local descent of the exact steady-state MSE J = tr Σ_e over the structured gains (L_i, M_ij; W fixed).

The min-variance SDP minimises a bound tr(VQ) with a block-diagonal Q; where the best Q for the
exact MSE is far from block-diagonal, its gains are not a local optimum of J itself. J is smooth
wherever ρ(S) < 1, with an adjoint gradient: Σ_e = SΣ_eSᵀ + V and X = SᵀXS + I give
J = tr(VX) and

    dJ = 2 tr(X S Σ_e dSᵀ) + tr(X dV),    dV_ii = d(L_iΣ_iL_iᵀ),

so ∂J/∂S = 2XSΣ_e (pulled back to the gains by :class:`StructuredGains`) and ∂J/∂L_i gains
2X_iiL_iΣ_i from the measurement noise. The descent (:func:`dse_engine.synthesis.descent.descend`: BFGS
with a backtracking line search, stopped on the relative gradient norm or its budget) starts from a
block-diagonal Hessian estimate (:func:`_metric`); a trial step that leaves ρ(S) < ``limit`` is a failed
trial (J = ∞ there), and J → ∞ as ρ(S) → 1, so every iterate is stable. The gains it returns carry no
Lyapunov matrix: :func:`certify` gives them one, X for S/μ, whose bound tr(VX)/δ is the exact MSE when μ = 1.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov

from dse_engine.checks.evaluation import BLOCKED_STEIN_STATES
from dse_engine.checks.performance import mse_bound, noise_covariance
from dse_engine.checks.stein import stein_pair
from dse_engine.checks.verification import (
    MIN_DECREASE,
    ErrorDynamics,
    certified_rate,
    lyapunov_certificate,
    lyapunov_decrease,
)
from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.synthesis.descent import TOLERANCE, DescentReport, Metric, descend
from dse_engine.synthesis.ladder import DESCENT_RADIUS
from dse_engine.synthesis.structured_gains import StructuredGains

# The descent's default budget (the plan's rung states its own): an evaluation is two Stein solves of size N·n_x.
ITERATIONS = 1500
EVALUATIONS = 10000
# An iterate's Stein certificate has its rounding bound below this fraction of its decrease, so the MSE bound it
# proves, tr(VX)/(decrease − rounding), is within 2 % of the exact MSE tr(VX) (1/(1 − 0.018) ≈ 1.018; the decrease
# itself is 1 up to rounding). A tighter margin keeps gains the old search reached (0.01: a random 3-node plant
# ended 2·10⁻⁶ higher), a looser one loosens the bound (0.1: up to 11 %).
RESOLVED = 0.018
BELOW_RATE = 1 - 1e-4  # with options.rate the descent keeps ρ(S) < rate·BELOW_RATE
LIMIT_BAND = 1e-4  # a ρ(S) within this fraction of the search's limit is at the limit
FRACTIONS = (1.0, 0.999, 0.99, 0.9, 0.5)  # certify(): μ = ρ + f·(target − ρ)
RATE_SLACK = 0.01  # certify(): how much looser an MSE bound may be to certify a rate below 1 as well
# Up to this many gains θ, BFGS keeps a dense inverse-Hessian estimate (θ² floats: 128 MB here); beyond, L-BFGS
# with MEMORY pairs on top of the block metric applied as an operator (20 nodes × 40 states: θ ≈ 67 000, 36 GB dense).
DENSE_PARAMETERS = 4000
MEMORY = 10


def exact_mse_and_gradient(problem: Problem, gains: Gains) -> tuple[float, Gains] | None:
    """J = tr Σ_e of ``gains`` and ∂J/∂(L_i, M_ij) as gains-shaped matrices; None unless ρ(S) < 1."""
    vector = StructuredGains(problem, gains.W)
    value, gradient = _Objective(problem, vector, limit=1.0, resolved=False).mse_and_gradient(vector.pack(gains))
    if not np.isfinite(value):
        return None
    return value, vector.unpack(gradient)


def _stein_pair(
    problem: Problem, gains: Gains, S: Matrix, radius: float | None = None
) -> tuple[Matrix, Matrix, float] | None:
    """Σ_e = SΣ_eSᵀ + V, X = SᵀXS + I and ρ(S) (``radius``, if known); None when ρ(S) ≥ 1 (below
    :data:`BLOCKED_STEIN_STATES`) or either solution is not finite or tr Σ_e ≤ 0. The solutions mean something
    only where ρ(S) < 1, which the caller tests on the radius returned.

    From :data:`BLOCKED_STEIN_STATES` on, both from one real Schur form (:func:`stein_pair`, which gives S's
    eigenvalues as well: 3–4× faster than two of scipy's solves and an eigenvalue problem at N·n_x = 800).
    """
    V, identity = noise_covariance(problem, gains), np.eye(S.shape[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        pair = stein_pair(S, V, identity) if S.shape[0] >= BLOCKED_STEIN_STATES else None
        if pair is not None:
            covariance, adjoint, eigenvalues = pair
            radius = float(np.max(np.abs(eigenvalues)))
        else:
            radius = _radius(S) if radius is None else radius
            if not radius < 1:
                return None
            covariance = solve_discrete_lyapunov(S, V)
            adjoint = solve_discrete_lyapunov(S.T, identity)
    covariance, adjoint = (covariance + covariance.T) / 2, (adjoint + adjoint.T) / 2
    finite = np.all(np.isfinite(covariance)) and np.all(np.isfinite(adjoint))
    return (covariance, adjoint, radius) if finite and np.trace(covariance) > 0 else None


def _resolved(S: Matrix, X: Matrix, margin: float = 1.0) -> bool:
    """Whether the Stein certificate X of S is resolved with ``margin``·:data:`RESOLVED` to spare: its decrease
    λ_min(X − SᵀXS) reaches the verification's minimum and its rounding bound is below RESOLVED·margin of it."""
    decrease, rounding = lyapunov_decrease(S, X)
    return decrease >= MIN_DECREASE and rounding < margin * RESOLVED * decrease


def _radius(S: Matrix) -> float:
    """ρ(S) at a point of the search (the search's own figure; the verification computes its own)."""
    return float(np.max(np.abs(np.linalg.eigvals(S))))


class _Objective:
    """J and ∂J/∂θ at θ, ∞ where ρ(S) ≥ ``limit`` or (``resolved``) where the verification's Stein certificate
    (X − SᵀXS = I, the adjoint X) would not be resolved in floating point with a margin (:data:`RESOLVED`), so
    that every iterate of the descent verifies."""

    def __init__(self, problem: Problem, vector: StructuredGains, limit: float, resolved: bool = True):
        self.problem, self.vector, self.limit, self.resolved = problem, vector, limit, resolved

    def mse_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        problem, n = self.problem, self.problem.n_states
        gains = self.vector.unpack(theta)
        S = self.vector.error_matrix(gains)
        radius = _radius(S) if S.shape[0] < BLOCKED_STEIN_STATES else None  # large: from the Stein solves' Schur form
        if radius is not None and not radius < self.limit:
            return np.inf, np.zeros_like(theta)  # no Stein solve outside the region
        solutions = _stein_pair(problem, gains, S, radius)
        if solutions is None or not solutions[2] < self.limit:
            return np.inf, np.zeros_like(theta)
        covariance, adjoint, _ = solutions
        if self.resolved and not _resolved(S, adjoint):
            return np.inf, np.zeros_like(theta)  # gains the independent check could not verify: outside the search
        value = float(np.trace(covariance))
        gradient = self.vector.pull_back(2 * adjoint @ S @ covariance)
        start = 0  # θ begins with vec L_1, …, vec L_N: their share of dV
        for i, (gain, sigma) in enumerate(zip(gains.L, problem.noise.measurement, strict=True)):
            size = gain.size
            block = adjoint[i * n : (i + 1) * n, i * n : (i + 1) * n]
            gradient[start : start + size] += (2 * block @ gain @ sigma).ravel()
            start += size
        return value, gradient


def _metric(problem: Problem, vector: StructuredGains, theta: np.ndarray) -> Metric | None:
    """An inverse Hessian estimate at θ for the descent's first steps, block-diagonal by the rows of S.

    Node i's gains K_i = (L_i, M_ij, …) move row i of S only, dS_i = dK_iE_i (E_i: C_i at block column i,
    +I at column j and −I at column i for each M_ij). With Σ_e and X held fixed, J changes to second
    order by tr(X_ii dK_i R_i dK_iᵀ), R_i = E_iΣ_eE_iᵀ + blkdiag(Σ_i, 0) (the second from dV): that
    is the Hessian block 2·X_ii ⊗ R_i in row-major order. Without it BFGS starts from the identity,
    whose scale is wrong by orders of magnitude where the gains are (G_b: entries up to 10⁴).

    Up to :data:`DENSE_PARAMETERS` gains, the dense matrix (for BFGS); beyond, the same as an operator
    (:class:`_BlockMetric`, for L-BFGS), whose blocks are never formed.
    """
    gains = vector.unpack(theta)
    solutions = _stein_pair(problem, gains, vector.error_matrix(gains))
    if solutions is None:
        return None
    covariance, adjoint, _ = solutions
    if theta.size > DENSE_PARAMETERS:
        return _BlockMetric.of(_node_blocks(problem, vector, covariance, adjoint))
    inverse = np.zeros((theta.size, theta.size))
    for index, adjoint_block, R in _node_blocks(problem, vector, covariance, adjoint):
        block = 2 * np.kron(adjoint_block, R)
        try:
            block_inverse = np.linalg.inv((block + block.T) / 2)
        except np.linalg.LinAlgError:
            return None
        inverse[np.ix_(index, index)] = (block_inverse + block_inverse.T) / 2
    if not np.all(np.isfinite(inverse)):
        return None
    try:
        np.linalg.cholesky(inverse)  # BFGS refuses an estimate that rounding left indefinite: then it starts from I
    except np.linalg.LinAlgError:
        return None
    return inverse


def _node_blocks(
    problem: Problem, vector: StructuredGains, covariance: Matrix, adjoint: Matrix
) -> list[tuple[np.ndarray, Matrix, Matrix]]:
    """Per node i: the positions in θ of K_i's entries in row-major order, X_ii and R_i (:func:`_metric`)."""
    n, N = problem.n_states, problem.n_nodes
    offsets = np.cumsum([0] + [rows * columns for rows, columns in vector.shapes])
    blocks = []
    for i, c in enumerate(problem.C):
        p, in_edges = c.shape[0], problem.in_edges[i]
        width = p + n * len(in_edges)
        E = np.zeros((width, N * n))
        E[:p, i * n : (i + 1) * n] = c
        columns = [offsets[i] + a * p + np.arange(p) for a in range(n)]  # L_i[a, :]
        for k_index, k in enumerate(in_edges):
            j, rows = problem.edges[k][0], slice(p + k_index * n, p + (k_index + 1) * n)
            E[rows, j * n : (j + 1) * n] += np.eye(n)
            E[rows, i * n : (i + 1) * n] -= np.eye(n)
            for a in range(n):
                columns[a] = np.concatenate([columns[a], offsets[N + k] + a * n + np.arange(n)])
        R = E @ covariance @ E.T
        R[:p, :p] += problem.noise.measurement[i]
        blocks.append((np.concatenate(columns), adjoint[i * n : (i + 1) * n, i * n : (i + 1) * n], R))
    return blocks


class _BlockMetric:
    """The block metric of :func:`_metric` as an operator: (2·X_ii ⊗ R_i)⁻¹ vec K_i = vec(½·X_ii⁻¹ K_i R_i⁻¹)
    (row-major vec), node by node, from the Cholesky factors of X_ii (n × n) and R_i (in-degree·n + p square)."""

    def __init__(self, nodes: list[tuple[np.ndarray, Matrix, Matrix]]):
        self.nodes = nodes  # (positions in θ, X_ii⁻¹, R_i⁻¹) per node

    @classmethod
    def of(cls, blocks: list[tuple[np.ndarray, Matrix, Matrix]]) -> _BlockMetric | None:
        nodes = []
        for index, adjoint_block, R in blocks:
            try:
                inverses = [_spd_inverse(adjoint_block), _spd_inverse(R)]
            except np.linalg.LinAlgError:
                return None  # rounding left a block indefinite: the descent starts from the identity
            nodes.append((index, *inverses))
        return cls(nodes)

    def __call__(self, v: np.ndarray) -> np.ndarray:
        out = np.zeros_like(v)
        for index, adjoint_inverse, R_inverse in self.nodes:
            K = v[index].reshape(adjoint_inverse.shape[0], R_inverse.shape[0])
            out[index] = (0.5 * adjoint_inverse @ K @ R_inverse).ravel()
        return out


def _spd_inverse(matrix: Matrix) -> Matrix:
    """The inverse of a symmetric positive definite matrix, by its Cholesky factor (LinAlgError if it is not)."""
    factor = np.linalg.cholesky((matrix + matrix.T) / 2)
    inverse_factor = np.linalg.inv(factor)
    inverse = inverse_factor.T @ inverse_factor
    if not np.all(np.isfinite(inverse)):
        raise np.linalg.LinAlgError("not finite")
    return inverse


@dataclass(frozen=True)
class MseDescent:
    """What :func:`minimise_mse` found: the best gains met, their exact MSE and ρ(S), the report, the limit."""

    gains: Gains
    mse: float
    radius: float
    report: DescentReport
    limit: float
    rounding_bound: bool = False  # whether the gains sit near the search's bound on the Stein certificate's rounding

    @property
    def at_limit(self) -> bool:
        """Whether the gains sit on the search's bound ρ(S) < limit (the descent may then stop short of a gradient
        zero: the bound, not the MSE, holds it)."""
        return self.radius >= self.limit * (1 - LIMIT_BAND)

    def describe(self) -> str:
        """The history note's account: iterations, the MSE before and after, the gradient norm, why it stopped."""
        text = self.report.describe().replace("objective", "exact MSE", 1)
        if self.at_limit and self.report.reason != "converged":
            text += f", with ρ(S) = {self.radius:.6g} at the search's limit {self.limit:.6g}"
        if self.rounding_bound and self.report.reason != "converged":
            text += (
                ", with the Stein certificate's rounding bound near its limit in the search (larger gains would not"
                " verify in floating point)"
            )
        return text


def descent_limit(problem: Problem, gains: Gains, rate: float | None = None, radius: float = DESCENT_RADIUS) -> float:
    """The bound on ρ(S) the descent keeps: just below options.rate when required (:data:`BELOW_RATE`: at the rate
    itself no Q certifies it in floating point), else max(``radius``, ρ(S) of the start).

    Where a mode no sensor sees feeds little noise, the MSE keeps falling (by well under 0.1 %) as ρ(S) → 1,
    towards gains whose errors never die out and whose verification cannot be resolved in floating point; on a
    finely sampled, lightly damped plant (every |λ(A)| near 1) the optimum itself has ρ(S) ≈ 0.998.
    """
    if rate is not None:
        return rate * BELOW_RATE
    vector = StructuredGains(problem, gains.W)
    return max(radius, _radius(vector.error_matrix(gains)) * (1 + 1e-9))


def minimise_mse(
    problem: Problem,
    gains: Gains,
    *,
    limit: float | None = None,
    iterations: int = ITERATIONS,
    evaluations: int = EVALUATIONS,
    tolerance: float = TOLERANCE,
    stop: Callable[[], bool] | None = None,
) -> MseDescent:
    """The exact MSE descended from ``gains`` (ρ(S) < ``limit`` throughout) by :func:`descend`, with the block metric
    of :func:`_metric` as its first inverse Hessian; the best gains met (``gains`` themselves when no step lowers
    the MSE). ``limit`` defaults to :func:`descent_limit`."""
    vector = StructuredGains(problem, gains.W)
    if limit is None:
        limit = descent_limit(problem, gains)
    objective = _Objective(problem, vector, limit)
    theta = vector.pack(gains)
    with np.errstate(all="ignore"):
        report = descend(
            objective.mse_and_gradient,
            theta,
            metric=_metric(problem, vector, theta),
            memory=MEMORY if theta.size > DENSE_PARAMETERS else None,
            tolerance=tolerance,
            iterations=iterations,
            evaluations=evaluations,
            stop=stop,
        )
    descended = vector.unpack(report.theta)
    S = vector.error_matrix(descended)
    solutions = _stein_pair(problem, descended, S)
    near = solutions is not None and not _resolved(S, solutions[1], margin=0.5)
    return MseDescent(descended, report.value, _radius(S), report, limit, near)


def certify(
    problem: Problem, dynamics: ErrorDynamics, rate: float | None = None, stein: Matrix | None = None
) -> Matrix | None:
    """A full Q for the descended gains (their S and ρ(S)): X solving X − (S/μ)ᵀX(S/μ) = I, so SᵀXS ⪯ μ²X.

    μ = ρ + f·(target − ρ) for f in :data:`FRACTIONS`, target the required ``rate`` or 1. Without a rate,
    f = 1 is μ = 1: X − SᵀXS = I (``stein``, the verification's X, if given) and the bound tr(VX)/δ is the
    exact MSE (X = Σ_t (Sᵗ)ᵀSᵗ), but that X may prove no rate below 1 in floating point (the paper's G_a:
    X up to 10¹⁰). So: the X with the tightest MSE bound (:func:`mse_bound`) among those that certify the
    required rate; without one, the first X that also certifies a rate below 1 at a bound within
    :data:`RATE_SLACK` of the tightest, else the tightest. None when no μ certifies the required rate.
    """
    S, radius, target = dynamics.S, dynamics.spectral_radius, rate or 1.0
    found = []  # (MSE bound, whether it certifies a rate below 1, X)
    for fraction in FRACTIONS:
        mu = radius + fraction * (target - radius)
        X = stein if mu == 1 and stein is not None else lyapunov_certificate(S / mu)
        if X is None:
            continue
        certified = certified_rate(S, X)
        if rate is not None and (certified is None or certified > rate):
            continue
        bound = mse_bound(problem, dynamics, X)
        found.append((np.inf if bound is None else bound, certified is not None and certified < 1, X))
    if not found:
        return None
    tightest = min(bound for bound, _, _ in found)
    with_rate = [X for bound, proves, X in found if proves and bound <= tightest * (1 + RATE_SLACK)]
    return with_rate[0] if with_rate else next(X for bound, _, X in found if bound == tightest)
