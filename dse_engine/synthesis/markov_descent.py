"""Local descent of the exact MSE under bursty loss over the structured gains (L_i, M_ij; W fixed).

Under bursty loss the error is a Markov jump linear system (:mod:`dse_engine.checks.markov_loss`): the mode
moments solve Q = 𝓛(Q) + f, f_m = Σ_{m'} P(m' → m) π_{m'} V, and the exact MSE is J = Σ_m tr Q_m. With the adjoint
tuple X = 𝓛*(X) + I, 𝓛*(X)_m = A_mᵀ X̃_m A_m + spread*(X̃_m) and X̃_m = Σ_{m'} P(m → m') X_{m'}, J = ⟨X, f⟩ and

    dJ = Σ_m ⟨X̃_m, d(A_m Q_m A_mᵀ + spread(Q_m))⟩ + ⟨Σ_m π_m X̃_m, dV⟩.

A_m = S + Σ_k ℓ_k(m) G_k is linear in S (G_k moves K_k = S_ij, edge j → i, to block (i, i); ℓ_k(m) the bursty
edges' 0/1 states and the memoryless ones' p_k), so with H_m = 2 X̃_m A_m Q_m, ∂J/∂S = Σ_m H_m plus, at block (i, j)
of each edge, Σ_m ℓ_k(m)(H_m,ii − H_m,ij) and, for a memoryless edge, 2 p_k(1 − p_k) Σ_m X̃_m,ii K_k D_k(Q_m)
(D_k(Q) = Q_ii − Q_ij − Q_ji + Q_jj, the spread's argument). :class:`StructuredGains` pulls it back to θ, and
∂J/∂L_i gains 2 Y_ii L_i Σ_i from the measurement noise, Y = Σ_m π_m X̃_m. ρ(𝓛)'s gradient (almost everywhere) is
the same pull-back of ⟨U, d𝓛(V)⟩/⟨U, V⟩ for the Perron pair 𝓛(V) = ρV, 𝓛*(U) = ρU.

The region: X ≻ 0 in every mode proves ρ(𝓛) < 1 (X − 𝓛*(X) = I ≻ 0, a Lyapunov theorem for positive maps), so
J = ∞ where it is not, and where ρ(S) ≥ the search's limit or S's own Stein certificate would not be resolved in
floating point (the verification's test without loss, which every design passes too). 𝓛 is formed on the packed
symmetric tuples (:meth:`JumpSecondMoment.formed`) and one LU factorisation gives Q and X; the descent runs up to
:data:`~dse_engine.synthesis.ladder.MARKOV_DESCENT_UNKNOWNS` unknowns. Two searches, both by
:func:`~dse_engine.synthesis.descent.descend`, as :mod:`dse_engine.synthesis.delay_design` does for late messages:
BFGS on ρ(𝓛) until it is at most MARKOV_STABLE_RADIUS (only from gains that are not mean-square stable), then BFGS
on J. What they return is judged by the exact Markov test and the verification alone. Where the gains grow large
(an unstable 3-node ring at Σ_w = 0.01·I: M_ij up to 10²) the MSE's curvature spans decades and BFGS may end at its
rounding floor rather than at a gradient zero; its report says which (benchmarks/bursty_min_variance.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from dse_engine.checks.evaluation import lyapunov_certificate
from dse_engine.checks.markov_loss import MarkovLoss
from dse_engine.checks.second_moment import SecondMoment, noise_input
from dse_engine.model.gains import Gains
from dse_engine.model.loss_model import EdgeChains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem
from dse_engine.synthesis.delay_design import _first_metric
from dse_engine.synthesis.descent import TOLERANCE, DescentReport, Objective, descend
from dse_engine.synthesis.ladder import DESCENT_RADIUS, MARKOV_DESCENT_UNKNOWNS, MARKOV_STABLE_RADIUS
from dse_engine.synthesis.structured_gains import StructuredGains
from dse_engine.synthesis.variance_descent import MseDescent, _radius, _resolved

RADIUS_SEARCH = "spectral radius of the Markov second-moment map"
MSE_SEARCH = "exact MSE of the Markov jump error system"
ITERATIONS = 300  # of each search
EVALUATIONS = 3000


@dataclass(frozen=True)
class JumpPoint:
    """The Markov jump error system of one θ: its gains, S, the analysis and 𝓛 formed (None beyond the size)."""

    gains: Gains
    S: Matrix
    markov: MarkovLoss
    formed: Matrix | None


class MarkovGains:
    """θ ↦ the Markov jump error system of the gains under ``chains``; J and ρ(𝓛) with their gradients on θ.

    Both are ∞ where ρ(S) ≥ ``limit`` or S's Stein certificate is not resolved (:func:`_resolved`); J also where
    the adjoint tuple is not positive definite (then ρ(𝓛) ≥ 1 or the solve lost it to rounding).
    """

    def __init__(self, problem: Problem, W: Matrix, chains: EdgeChains, noise: Noise, limit: float = DESCENT_RADIUS):
        self.problem, self.chains, self.noise, self.limit = problem, chains, noise, limit
        self.vector = StructuredGains(problem, W)
        self.lowest_radius = np.inf  # the least ρ(𝓛) evaluated (the stabilising search stops on it)

    def point(self, theta: np.ndarray) -> JumpPoint | None:
        """The system at θ, None outside the region of ρ(S) (where no evaluation is made)."""
        gains = self.vector.unpack(theta)
        S = self.vector.error_matrix(gains)
        if not _radius(S) < self.limit:
            return None
        X = lyapunov_certificate(S)
        if X is None or not _resolved(S, X):
            return None
        markov = MarkovLoss(SecondMoment(self.problem, S), self.chains)
        fits = markov.refusal is None and markov.system.unknowns <= MARKOV_DESCENT_UNKNOWNS
        return JumpPoint(gains, S, markov, markov.system.formed() if fits else None)

    def mse_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        outside = np.inf, np.zeros_like(theta)
        point = self.point(theta)
        if point is None or point.formed is None:
            return outside
        system = point.markov.system
        V = noise_input(self.problem, point.gains, self.noise)
        identity = np.broadcast_to(np.eye(system.D), (system.M, system.D, system.D))
        with np.errstate(all="ignore"):
            factor = scipy.linalg.lu_factor(np.eye(system.unknowns) - point.formed, check_finite=False)
            moments = system._unpack(scipy.linalg.lu_solve(factor, system._pack(system.forcing(V))))
            adjoint = system._unpack(scipy.linalg.lu_solve(factor, system._pack(identity), trans=1))
        if not (np.all(np.isfinite(moments)) and np.all(np.isfinite(adjoint))):
            return outside
        if not np.all(np.linalg.eigvalsh(adjoint)[:, 0] > 0):
            return outside  # ρ(𝓛) ≥ 1, or the solve is not resolved: outside the search
        noise_weight = np.tensordot(system.weights, system.mix_back(adjoint), axes=1)
        gradient = self.vector.pull_back(self._on_S(point, adjoint, moments))
        n, start = self.problem.n_states, 0
        for i, (gain, sigma) in enumerate(zip(point.gains.L, self.noise.measurement, strict=True)):
            block = noise_weight[i * n : (i + 1) * n, i * n : (i + 1) * n]
            gradient[start : start + gain.size] += (2 * block @ gain @ sigma).ravel()
            start += gain.size
        return float(np.trace(moments.sum(axis=0))), gradient

    def radius_and_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """ρ(𝓛) and its gradient from the Perron pair of the formed map (the eigenvalue of largest real part is ρ:
        𝓛 is positive, so ρ is an eigenvalue and no other has a larger real part)."""
        point = self.point(theta)
        if point is None or point.formed is None:
            return np.inf, np.zeros_like(theta)
        values, left, right = scipy.linalg.eig(point.formed, left=True, right=True)
        k = int(np.argmax(values.real))
        radius = float(values[k].real)
        self.lowest_radius = min(self.lowest_radius, radius)
        u, v = (_real(vector[:, k]) for vector in (left, right))
        overlap = float(u @ v)
        if abs(overlap) < 1e-14 * np.linalg.norm(u) * np.linalg.norm(v):
            return radius, np.zeros_like(theta)
        system = point.markov.system
        on_S = self._on_S(point, system._unpack(u), system._unpack(v)) / overlap
        return radius, self.vector.pull_back(on_S)

    def _on_S(self, point: JumpPoint, left: Matrix, right: Matrix) -> Matrix:
        """∂⟨left, 𝓛(right)⟩/∂S for symmetric tuples ``left`` and ``right`` (M, D, D), 𝓛 moved through S alone."""
        markov, moment = point.markov, point.markov.moment
        N, n, M = moment.N, moment.n, markov.modes
        mixed = markov.system.mix_back(left)
        H = 2 * mixed @ markov.system.means @ right
        gradient = H.sum(axis=0)
        blocks = gradient.reshape(N, n, N, n)
        H4, mixed4, right4 = (T.reshape(M, N, n, N, n) for T in (H, mixed, right))
        spread = markov.averaged * (1 - markov.averaged)
        for k, (j, i) in enumerate(zip(moment.sources, moment.targets, strict=True)):
            weights = markov.losses[:, k]
            if np.any(weights):
                blocks[i, :, j, :] += np.tensordot(weights, H4[:, i, :, i, :] - H4[:, i, :, j, :], axes=1)
            if spread[k] > 0:  # the memoryless edge's spread, at block (i, i) of 𝓛(right)
                right_k = right4[:, i, :, i, :] - right4[:, i, :, j, :] - right4[:, j, :, i, :] + right4[:, j, :, j, :]
                blocks[i, :, j, :] += 2 * spread[k] * (mixed4[:, i, :, i, :] @ moment.couplings[k] @ right_k).sum(0)
        return gradient


def _real(vector: np.ndarray) -> np.ndarray:
    """An eigenvector of a real eigenvalue of a real matrix as a real vector (its real or imaginary part)."""
    return vector.real if np.linalg.norm(vector.real) >= np.linalg.norm(vector.imag) else vector.imag


@dataclass(frozen=True)
class MarkovDesign:
    """Gains searched for the bursty loss, what each search did and (if it ran) the MSE search's account in the
    terms of the lossless descent (:class:`MseDescent`: its limit on ρ(S), the Stein certificate's rounding)."""

    gains: Gains
    searches: tuple[tuple[str, DescentReport], ...]
    descent: MseDescent | None = None

    def describe(self) -> str:
        """The history note's account of each search."""
        texts = [
            self.descent.describe() if name == MSE_SEARCH and self.descent else report.describe()
            for name, report in self.searches
        ]
        return "; ".join(f"{name}: {text}" for (name, _), text in zip(self.searches, texts, strict=True)) or (
            "no search ran"
        )

    @property
    def converged(self) -> bool:
        """Whether the MSE search ended at a gradient zero (its relative gradient norm at the tolerance)."""
        return self.descent is not None and self.descent.report.reason == "converged"

    def summary(self) -> str:
        """The result's account of the MSE search: iterations, the MSE before and after, why it stopped."""
        return self.descent.describe() if self.descent else self.describe()


def descend_markov_mse(
    problem: Problem,
    start: Gains,
    *,
    limit: float = DESCENT_RADIUS,
    iterations: int = ITERATIONS,
    evaluations: int = EVALUATIONS,
    tolerance: float = TOLERANCE,
    stop: Callable[[], bool] | None = None,
) -> MarkovDesign:
    """Gains for options.link_loss's chains from ``start`` (W kept; ρ(S) < ``limit`` throughout): where J is not
    finite there (not mean-square stable), first BFGS on ρ(𝓛) until ρ(𝓛) ≤ MARKOV_STABLE_RADIUS; then BFGS on
    the exact Markov MSE J."""
    structure = MarkovGains(problem, start.W, problem.link_chains, problem.noise, limit)
    theta = structure.vector.pack(start)
    searches: list[tuple[str, DescentReport]] = []

    def search(name: str, function: Objective, theta: np.ndarray, until: Callable[[], bool] | None) -> np.ndarray:
        metric = _first_metric(problem, structure, function, theta)
        with np.errstate(all="ignore"):
            report = descend(
                function,
                theta,
                metric=metric,
                iterations=iterations,
                evaluations=evaluations,
                tolerance=tolerance,
                stop=until,
            )
        searches.append((name, report))
        return report.theta

    def stable() -> bool:
        return structure.lowest_radius <= MARKOV_STABLE_RADIUS or bool(stop and stop())

    if structure.point(theta) is None:
        return MarkovDesign(start, ())  # outside the region of ρ(S): no evaluation is made
    if not np.isfinite(structure.mse_and_gradient(theta)[0]):
        theta = search(RADIUS_SEARCH, structure.radius_and_gradient, theta, stable)
    descent = None
    if np.isfinite(structure.mse_and_gradient(theta)[0]):
        theta = search(MSE_SEARCH, structure.mse_and_gradient, theta, stop)
        gains = structure.vector.unpack(theta)
        S = structure.vector.error_matrix(gains)
        X = lyapunov_certificate(S)
        near = X is None or not _resolved(S, X, margin=0.5)
        report = searches[-1][1]
        descent = MseDescent(gains, report.value, _radius(S), report, limit, near)
    return MarkovDesign(structure.vector.unpack(theta), tuple(searches), descent)
