"""Late messages: the error system of given gains when edge j → i delivers x̂_j d_ij steps late.

Node i then has x̂_j(t − d) in place of x̂_j(t) and uses z_ij = A^d x̂_j(t − d) (plus the known inputs of those
d steps) in every term of eq. (observer). Since x(t) = A^d x(t − d) + Σ_{s<d} A^s (B u(t−1−s) + w(t−1−s)),

    x(t) − z_ij = A^d e_j(t − d) + r_d(t),    r_d(t) = Σ_{s=0}^{d−1} A^s w(t−1−s),

and the error of node i obeys

    e_i(t+1) = (ϖ_ii A + L_i C_i − Σ_j M_ij) e_i(t) + Σ_j (ϖ_ij A + M_ij)(A^{d_ij} e_j(t − d_ij) + r_{d_ij}(t))
               + w(t) + L_i v_i(t)

(with every d_ij = 0 this is e(t+1) = S e(t) + (1⊗I) w + blkdiag(L_i) v). The delayed error system is linear in
the augmented state z(t) = (e(t), e(t−1), …, e(t−D), w(t−1), …, w(t−D)), D = max d_ij, of size
(D + 1)·N·n + D·n: z(t+1) = Z z(t) + G (w(t), v(t)). Its stability is ρ(Z) < 1 (the stored w are a nilpotent
shift, so ρ(Z) is that of the error copies), and the stationary error covariance is the e(t) block of the Stein
solution Σ_z = Z Σ_z Zᵀ + G Ψ Gᵀ, exact, dense, up to MAX_AUGMENTED_STATES.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance

from dse_engine.checks.evaluation import block_traces, spectral_radius
from dse_engine.checks.verification import certified_rate
from dse_engine.model.gains import GainsLike, as_gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

# The augmented system's size up to which its figures are computed (dense Stein solves; 2000 takes a few seconds).
MAX_AUGMENTED_STATES = 2000
DOUBLINGS = 64  # squarings of Z: 2⁶⁴ terms of the series, enough unless ρ(Z) is within 10⁻¹⁸ of 1
CERTIFICATE_FRACTIONS = (0.5, 0.1, 0.9)  # μ = ρ + f·(1 − ρ), tried in this order
SERIES_TAIL = 1e-18  # ‖Z^(2^k)‖_F below which the rest of the series is beneath rounding


def augmented_size(problem: Problem, delays: Sequence[int], depth: int | None = None) -> int:
    """(D + 1)·N·n + D·n, the size of the delayed error system (D: ``depth``, else the largest delay)."""
    D = max(delays, default=0) if depth is None else depth
    return (D + 1) * problem.n_nodes * problem.n_states + D * problem.n_states


@dataclass(frozen=True, eq=False)
class DelayedErrorSystem:
    """z(t+1) = Z z(t) + G (w(t), v(t)), z = (e(t), …, e(t−D), w(t−1), …, w(t−D)); e(t) is z's first N·n entries."""

    transition: Matrix  # Z
    noise_input: Matrix  # G: columns w(t) (n), then the stacked v(t)
    error_states: int  # N·n
    delays: tuple[int, ...]

    @property
    def spectral_radius(self) -> float:
        return spectral_radius(self.transition)

    def noise_covariance(self, noise: Noise) -> Matrix:
        """G Ψ Gᵀ, Ψ = blkdiag(Σ_w, Σ_1, …, Σ_N)."""
        n = noise.process.shape[0]
        psi = np.zeros((self.noise_input.shape[1],) * 2)
        psi[:n, :n] = noise.process
        psi[n:, n:] = noise.stacked_measurement()
        return self.noise_input @ psi @ self.noise_input.T

    def error_covariance(self, noise: Noise) -> Matrix | None:
        """The stationary covariance of e(t) (N·n square), or None when the system is not stable."""
        sigma = stationary_covariance(self.transition, self.noise_covariance(noise))
        return None if sigma is None else sigma[: self.error_states, : self.error_states]

    def certified_rate(self, radius: float | None = None) -> float | None:
        """A decay rate of e proven from the matrices: ‖R Z_b R⁻¹‖₂ with rounding allowance
        (:func:`~dse_engine.checks.verification.certified_rate`), X = RᵀR = Σ_t (Z_b/μ)ᵗᵀ(Z_b/μ)ᵗ for μ between
        ρ(Z) and 1; None when none is below 1. Z_b = D⁻¹ Z D (D: powers of 2, so Z_b is exact) has Z's
        eigenvalues: A^d and gains of 10⁴ give Z entries over many decades, where a certificate of Z itself is
        lost to rounding (G_b, 3 steps late: λ_min(X − ZᵀXZ) = −5·10¹⁷ from scipy's Stein solution).
        """
        radius = self.spectral_radius if radius is None else radius
        if not radius < 1:
            return None
        Z_b, _ = matrix_balance(self.transition, permute=False)
        for fraction in CERTIFICATE_FRACTIONS:
            mu = radius + fraction * (1 - radius)
            X = stationary_covariance((Z_b / mu).T, np.eye(Z_b.shape[0]))
            rate = None if X is None else certified_rate(Z_b, X)
            if rate is not None and rate < 1:
                return rate
        return None


def delayed_error_system(
    problem: Problem, gains: GainsLike, delays: Sequence[int], depth: int | None = None
) -> DelayedErrorSystem:
    """The delayed error system of ``gains`` with ``delays[k]`` steps on ``problem.edges[k]`` (module docstring),
    its state holding ``depth`` ≥ max(delays) past copies (default: max(delays))."""
    gains = as_gains(problem, gains)
    n, N, A = problem.n_states, problem.n_nodes, problem.A
    delays = tuple(int(d) for d in delays)
    D = max(delays, default=0) if depth is None else depth
    if max(delays, default=0) > D:
        raise ValueError(f"depth {D} is below the largest delay {max(delays)}")
    errors = N * n  # one copy e(t − k)
    size = augmented_size(problem, delays, D)
    stored = (D + 1) * errors  # where w(t − 1) starts
    Z = np.zeros((size, size))
    powers = [np.eye(n)]
    for _ in range(D):
        powers.append(A @ powers[-1])

    def rows(i: int) -> slice:
        return slice(i * n, (i + 1) * n)

    for i in range(N):
        Z[rows(i), rows(i)] += gains.W[i, i] * A + gains.L[i] @ problem.C[i]
    for (j, i), M, d in zip(problem.edges, gains.M, delays, strict=True):
        coupling = gains.W[i, j] * A + M  # S's block (i, j)
        Z[rows(i), rows(i)] -= M
        Z[rows(i), d * errors + j * n : d * errors + (j + 1) * n] += coupling @ powers[d]
        for s in range(d):  # r_d(t) = Σ_{s<d} A^s w(t−1−s), w(t−1−s) stored at slot s
            Z[rows(i), stored + s * n : stored + (s + 1) * n] += coupling @ powers[s]
    for k in range(D):  # e(t − k) moves to slot k + 1, w(t − 1 − k) to slot k + 1
        Z[(k + 1) * errors : (k + 2) * errors, k * errors : (k + 1) * errors] = np.eye(errors)
        if k + 1 < D:
            Z[stored + (k + 1) * n : stored + (k + 2) * n, stored + k * n : stored + (k + 1) * n] = np.eye(n)
    outputs = sum(c.shape[0] for c in problem.C)
    G = np.zeros((size, n + outputs))
    G[:errors, :n] = np.tile(np.eye(n), (N, 1))
    column = n
    for i, gain in enumerate(gains.L):
        G[rows(i), column : column + gain.shape[1]] = gain
        column += gain.shape[1]
    if D:
        G[stored : stored + n, :n] = np.eye(n)  # w(t) is stored as next step's w(t − 1)
    return DelayedErrorSystem(Z, G, errors, delays)


def stationary_covariance(Z: Matrix, V: Matrix) -> Matrix | None:
    """Σ = Σ_t Zᵗ V (Zᵗ)ᵀ by doubling (Σ ← Σ + PΣPᵀ, P ← P², so 2^k terms after k steps), None unless it converges.

    On delayed systems with gains of 10⁴ and A^d (G_b) the Stein solvers lose up to every digit (a negative
    MSE was seen), while the series, a sum of positive semidefinite terms, keeps them: it agrees with the Stein
    solution of S to 10⁻¹² where that one is accurate (no delays).
    """
    sigma, power = V.copy(), Z.copy()
    for _ in range(DOUBLINGS):
        sigma = sigma + power @ sigma @ power.T
        power = power @ power
        if not np.all(np.isfinite(power)):
            return None
        if np.linalg.norm(power) < SERIES_TAIL:
            sigma = (sigma + sigma.T) / 2
            return sigma if np.all(np.isfinite(sigma)) else None
    return None


@dataclass(frozen=True)
class DelayFigures:
    """What the delayed error system of given gains does: stability, its certificate, the exact stationary MSE."""

    delays: tuple[int, ...]
    augmented_states: int
    spectral_radius: float | None
    certified_rate: float | None  # a decay rate < 1 proven from the gains (DelayedErrorSystem.certified_rate)
    node_mse: tuple[float, ...] | None  # E‖x − x̂_i‖² per node, stationary, with the delays
    note: str | None  # why a figure is missing

    @property
    def steady_state_mse(self) -> float | None:
        return None if self.node_mse is None else float(sum(self.node_mse))

    @property
    def certified(self) -> bool:
        return self.certified_rate is not None

    @property
    def stable(self) -> bool:
        return self.spectral_radius is not None and self.spectral_radius < 1


def delay_figures(
    problem: Problem, gains: GainsLike, delays: Sequence[int], noise: Noise | None = None
) -> DelayFigures:
    """Stability, certificate and exact MSE (``noise``, problem.noise by default) of the delayed error system."""
    delays = tuple(int(d) for d in delays)
    size = augmented_size(problem, delays)
    if size > MAX_AUGMENTED_STATES:
        note = f"the delayed error system has {size} states; its figures are computed up to {MAX_AUGMENTED_STATES}"
        return DelayFigures(delays, size, None, None, None, note)
    system = delayed_error_system(problem, gains, delays)
    radius = system.spectral_radius
    if not radius < 1:
        note = f"with these delays the error diverges: ρ = {radius:.6g} ≥ 1 for the delayed error system"
        return DelayFigures(delays, size, radius, None, None, note)
    certified = system.certified_rate(radius)
    noise = problem.noise if noise is None else noise
    if noise is None:
        return DelayFigures(delays, size, radius, certified, None, "no noise model: give options.noise for the MSE")
    sigma = system.error_covariance(noise)
    if sigma is None:
        return DelayFigures(delays, size, radius, certified, None, "the Stein equation of the delayed system failed")
    return DelayFigures(delays, size, radius, certified, tuple(float(v) for v in block_traces(problem, sigma)), None)
