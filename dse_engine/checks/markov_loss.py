"""The exact mean-square analysis under bursty loss: the error as a Markov jump linear system.

With each edge's loss a two-state Markov chain (:mod:`dse_engine.model.loss_model`), the error obeys
e(t+1) = A_θ(t) e(t) + F ξ(t), A_θ = S + Σ_k θ_k G_k (G_k as in :mod:`dse_engine.checks.second_moment`), with
θ(t) the joint loss state of the edges, a Markov chain whose transition matrix is the Kronecker product of the
edges' 2 × 2 ones. e(t) depends on θ(0..t−1) only and θ(t+1) on θ(t) only, so the mode-conditioned second
moments Q_m = E[e eᵀ 1{θ = m}] follow (Costa, Fragoso and Marques, Discrete-Time Markov Jump Linear Systems, 2005)

    Q_m(t+1) = Σ_{m'} P(m' → m) (A_{m'} Q_{m'} A_{m'}ᵀ + π_{m'} F Ψ Fᵀ),

a positive linear map 𝓛 of the tuple (Q_m). The errors are mean-square stable iff ρ(𝓛) < 1; the stationary
tuple solves Q = 𝓛(Q) + (P-mixed π V) and E[e eᵀ] = Σ_m Q_m, whose diagonal blocks give the MSE per node.

Modes, exactly: only edges whose loss has memory (a + b ≠ 1) need a mode axis. An edge without memory is lost
independently of everything before, so it is averaged inside each mode as today's second-moment map averages
it: A X Aᵀ becomes S̄_m X S̄_mᵀ + Σ_k p_k(1 − p_k) G_k X G_kᵀ over those edges, with S̄_m = S + Σ_k ℓ_k(m) G_k,
ℓ_k(m) the bursty edges' 0/1 states and the memoryless ones' p_k. This is :class:`~dse_engine.checks.second_moment.
SecondMoment`'s T at the loss vector ℓ(m), so with no bursty edge 𝓛 is T itself. Fewer modes are not exact in
general: e_i depends on the past states of every edge upstream of node i, and a chain's state now is correlated
with its past, so block (i, j) of Σ conditioned on some edges' states needs the joint law of all of them; edges
into one receiver are not interchangeable either (their K_k differ). So no further reduction is made.

The transition acts per edge (a mode axis per bursty edge, a 2 × 2 contraction each), never as the
2^K × 2^K matrix. The tuple holds 2^K matrices of (N·n_x)²: the analysis is exact up to MAX_MODE_EDGES bursty
edges and MAX_MODE_ENTRIES = 2^K·(N·n_x)² numbers, and refused beyond, with the reason (never approximated).
𝓛 is formed on the symmetric matrices up to DENSE_UNKNOWNS unknowns (its eigenvalues and one dense solve), and
beyond applied by ARPACK (ρ) and GMRES (the stationary tuple).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import product

import numpy as np
import scipy.sparse.linalg

from dse_engine.checks.second_moment import SecondMoment, Symmetric
from dse_engine.model.loss_model import EdgeChains
from dse_engine.model.matrices import Matrix

MAX_MODE_EDGES = 12  # bursty edges: 4096 modes
MAX_MODE_ENTRIES = 4_000_000  # 2^K·(N·n_x)²: 32 MB per tuple of mode moments
DENSE_UNKNOWNS = 400  # 2^K·d(d + 1)/2 up to which 𝓛 is formed for its eigenvalues (~0.1 s there)
DENSE_SOLVE_UNKNOWNS = 2_000  # and for the stationary tuple (one dense solve, ~0.3 s and 32 MB there)
EIGEN_TOLERANCE = 1e-9  # relative accuracy of ρ asked of ARPACK, as of ρ(T_p)
EIGEN_BASIS = 20
EIGEN_RESTARTS = 300
SOLVE_TOLERANCE = 1e-10  # GMRES's relative residual, as for the independent stationary Σ
SOLVE_RESTART = 100
SOLVE_ROUNDS = 20


@dataclass(frozen=True)
class JumpRadius:
    """ρ(𝓛) and its Perron tuple (a start for the next one), or None with the reason."""

    value: float | None
    reason: str | None = None
    vector: Matrix | None = None


class JumpSecondMoment:
    """𝓛 for x(t+1) = A_θ(t) x(t) + noise, θ a vector of K independent two-state chains.

    ``means`` (2^K, D, D): A_m, the mode m's digits θ_1..θ_K in C order; ``transitions`` (K, 2, 2) with
    P_k[s, s'] = Pr(s' next | s now); ``stationary`` (K, 2); ``spread`` adds, per mode, the terms of any
    averaged (memoryless) randomness to A_m Q_m A_mᵀ.
    """

    def __init__(
        self,
        means: Matrix,
        transitions: Matrix,
        stationary: Matrix,
        spread: Callable[[Matrix], Matrix] | None = None,
    ):
        self.means, self.transitions, self.spread = means, transitions, spread
        self.K, self.M, self.D = len(transitions), means.shape[0], means.shape[1]
        weights = np.ones(1)
        for distribution in stationary:
            weights = np.kron(weights, distribution)
        self.weights = weights  # (M,): the joint stationary law, C order as the modes
        self.symmetric = Symmetric(self.D)

    @property
    def unknowns(self) -> int:
        return self.M * self.symmetric.dimension

    def mix(self, Y: Matrix) -> Matrix:
        """Σ_{m'} P(m' → m) Y_{m'} for every m, one 2 × 2 contraction per mode axis; Y is (..., M, D, D)."""
        shape = Y.shape
        lead, block = int(np.prod(shape[:-3], dtype=int)), shape[-1] * shape[-2]
        for k, P in enumerate(self.transitions):
            # digit k of the mode splits the modes into (before, θ_k, after): new[θ'] = Σ_θ P[θ, θ'] Y[θ]
            Y = P.T @ Y.reshape(lead * 2**k, 2, 2 ** (self.K - k - 1) * block)
        return Y.reshape(shape)

    def mix_back(self, Y: Matrix) -> Matrix:
        """Σ_{m'} P(m → m') Y_{m'} for every m, the adjoint of :meth:`mix` (for 𝓛*); Y is (M, D, D)."""
        block = self.D * self.D
        for k, P in enumerate(self.transitions):
            Y = P @ Y.reshape(2**k, 2, 2 ** (self.K - k - 1) * block)
        return Y.reshape(self.M, self.D, self.D)

    def apply(self, Q: Matrix) -> Matrix:
        """𝓛(Q) for Q of shape (..., M, D, D)."""
        Y = self.means @ Q @ self.means.transpose(0, 2, 1)
        if self.spread is not None:
            Y = Y + self.spread(Q)
        return self.mix(Y)

    def forcing(self, V: Matrix) -> Matrix:
        """The noise's part of the recursion at stationarity, Σ_{m'} P(m' → m) π_{m'} V = π_m V."""
        return self.mix(self.weights[:, None, None] * V[None])

    def _pack(self, Q: Matrix) -> Matrix:
        """(..., M, D, D) symmetric → (..., M·D(D + 1)/2), isometrically (off-diagonal entries ×√2)."""
        Q = (Q + np.swapaxes(Q, -1, -2)) / 2
        diagonal = np.diagonal(Q, axis1=-2, axis2=-1)
        upper = np.sqrt(2) * Q[..., self.symmetric.upper[0], self.symmetric.upper[1]]
        return np.concatenate([diagonal, upper], axis=-1).reshape((*Q.shape[:-3], -1))

    def _unpack(self, v: Matrix) -> Matrix:
        D = self.D
        v = v.reshape((*v.shape[:-1], self.M, -1))
        Q = np.zeros((*v.shape[:-1], D, D), dtype=v.dtype)
        rows, columns = self.symmetric.upper
        Q[..., rows, columns] = v[..., D:] / np.sqrt(2)
        Q = Q + np.swapaxes(Q, -1, -2)
        Q[..., np.arange(D), np.arange(D)] = v[..., :D]
        return Q

    def _packed(self, v: Matrix) -> Matrix:
        return self._pack(self.apply(self._unpack(v)))

    def formed(self) -> Matrix:
        """𝓛 on the packed symmetric tuples, applied to every basis tuple at once."""
        return self._packed(np.eye(self.unknowns)).T

    def _full(self, v: Matrix) -> Matrix:
        """𝓛 on a tuple of symmetric matrices as one vector, symmetrised against rounding (ARPACK's operator: no
        packing, which cost more than the products)."""
        Y = self.apply(v.reshape(self.M, self.D, self.D))
        return ((Y + Y.transpose(0, 2, 1)) / 2).ravel()

    def radius(self, start: Matrix | None = None) -> JumpRadius:
        """ρ(𝓛): the eigenvalues of the formed map up to DENSE_UNKNOWNS, ARPACK beyond (on the symmetric tuples:
        it starts on one and 𝓛 keeps them symmetric); ``start``: a neighbouring map's Perron tuple."""
        if self.unknowns <= DENSE_UNKNOWNS:
            return JumpRadius(float(np.max(np.abs(np.linalg.eigvals(self.formed())))))
        size = self.M * self.D * self.D
        operator = scipy.sparse.linalg.LinearOperator((size, size), matvec=self._full, dtype=float)
        identity = (self.weights[:, None, None] * np.eye(self.D)[None]).ravel()
        # k = 1: ρ(𝓛) is an eigenvalue with a positive semidefinite eigenvector (𝓛 is positive), which the start
        # (the stationary law times I, or a neighbour's Perron tuple) does not miss; measured on a 4-node ring of
        # N·n_x = 60 with 32 modes, k = 2 took twice the products for the same ρ to 10⁻¹⁰
        for first, basis in ((identity if start is None else start, EIGEN_BASIS), (identity, 2 * EIGEN_BASIS)):
            try:
                values, vectors = scipy.sparse.linalg.eigs(
                    operator, k=1, which="LM", v0=first, tol=EIGEN_TOLERANCE, ncv=basis, maxiter=EIGEN_RESTARTS
                )
            except scipy.sparse.linalg.ArpackError:
                continue
            vector = vectors[:, 0]
            vector = vector.real if np.linalg.norm(vector.real) >= np.linalg.norm(vector.imag) else vector.imag
            return JumpRadius(float(np.abs(values[0])), vector=vector)
        return JumpRadius(None, "the spectral radius of the Markov second-moment map did not converge")

    def stationary(self, V: Matrix) -> Matrix | None:
        """The stationary tuple Q = 𝓛(Q) + forcing(V) (requires ρ(𝓛) < 1); None if the solve fails."""
        forcing = self._pack(self.forcing(V))
        if self.unknowns <= DENSE_SOLVE_UNKNOWNS:
            solution = np.linalg.solve(np.eye(self.unknowns) - self.formed(), forcing)
        else:
            operator = scipy.sparse.linalg.LinearOperator(
                (self.unknowns,) * 2, matvec=lambda v: v - self._packed(v), dtype=float
            )
            solution, info = scipy.sparse.linalg.gmres(
                operator, forcing, rtol=SOLVE_TOLERANCE, restart=SOLVE_RESTART, maxiter=SOLVE_ROUNDS
            )
            if info != 0:
                return None
        return self._unpack(solution) if np.all(np.isfinite(solution)) else None


class MarkovLoss:
    """The Markov jump error system of one set of gains (their :class:`SecondMoment`) under ``chains``.

    ``every_edge``: give every lossy edge a mode axis, memoryless or not (the same answer with more modes; for
    tests of the reduction). ``refusal`` says why the analysis is not made (its size), else None.
    """

    def __init__(self, moment: SecondMoment, chains: EdgeChains, every_edge: bool = False):
        self.moment, self.chains = moment, chains
        self.mode_edges = np.flatnonzero(chains.lossy if every_edge else chains.bursty)
        K, d = len(self.mode_edges), moment.size
        self.refusal = None
        if K > MAX_MODE_EDGES or 2**K * d * d > MAX_MODE_ENTRIES:
            self.refusal = (
                f"the exact Markov analysis needs 2^{K} loss modes of (N·n_x)² = {d * d} numbers each; it is made"
                f" up to {MAX_MODE_EDGES} bursty edges and 2^K·(N·n_x)² = {MAX_MODE_ENTRIES:.3g}"
            )
            return
        self.averaged = chains.mean_loss.copy()
        self.averaged[self.mode_edges] = 0.0  # the mode edges' states enter the means, not the spread
        states = np.array(list(product((0.0, 1.0), repeat=K))).reshape(2**K, K)
        losses = np.tile(self.averaged, (2**K, 1))
        losses[:, self.mode_edges] = states
        self.losses = losses  # (modes, E): each mode's ℓ_k, the mode edges' 0/1 states and the others' p_k
        means = np.stack([moment.mean(loss) for loss in losses])
        self.system = JumpSecondMoment(
            means,
            chains.transitions()[self.mode_edges],
            chains.stationary()[self.mode_edges],
            self._spread if np.any(self.averaged > 0) else None,
        )
        self._radius: JumpRadius | None = None

    @property
    def modes(self) -> int:
        return 2 ** len(self.mode_edges)

    def _spread(self, Q: Matrix) -> Matrix:
        """Σ_k p_k(1 − p_k) G_k Q_m G_kᵀ over the averaged edges, for every mode: block (i, i) only."""
        moment = self.moment
        N, n = moment.N, moment.n
        X = Q.reshape((*Q.shape[:-2], N, n, N, n))
        result = np.zeros_like(X)
        for k in np.flatnonzero(self.averaged > 0):
            j, i, K = moment.sources[k], moment.targets[k], moment.couplings[k]
            difference = X[..., i, :, i, :] - X[..., i, :, j, :] - X[..., j, :, i, :] + X[..., j, :, j, :]
            result[..., i, :, i, :] += self.averaged[k] * (1 - self.averaged[k]) * (K @ difference @ K.T)
        return result.reshape(Q.shape)

    def radius(self, start: Matrix | None = None) -> JumpRadius:
        """ρ(𝓛): mean-square stable iff below 1; ``start``: a Perron tuple of a neighbouring chain (same modes)."""
        if self.refusal is not None:
            return JumpRadius(None, self.refusal)
        if self._radius is None:
            self._radius = self.system.radius(start)
        return self._radius

    def covariance(self, V: Matrix) -> tuple[Matrix | None, str | None]:
        """E[e eᵀ] = Σ_m Q_m in steady state with noise input ``V`` (F Ψ Fᵀ), or None and why not."""
        radius = self.radius()
        if radius.value is None:
            return None, radius.reason
        if not radius.value < 1:
            return None, "not mean-square stable under this loss model"
        tuple_ = self.system.stationary(V)
        if tuple_ is None:
            return None, "the stationary Markov second moment did not converge"
        return tuple_.sum(axis=0), None
