"""The figures of one set of gains, each computed once, when first read: :class:`Evaluation`.

The verification (:mod:`~dse_engine.checks.verification`), the certificate and performance figures
(:mod:`~dse_engine.checks.performance`, :mod:`~dse_engine.checks.loss`), the simulations
(:mod:`dse_engine.simulation.stochastic`) and the objectives' comparisons all read the same figures of the
same gains: the error matrix S and ρ(S), the Stein solution X of (S/λ)ᵀX(S/λ) − X = −I, the steady-state
covariance and exact MSE, the second-moment map with lost messages, its spectral radius ρ(T_p), the exact
lossy MSE and the loss margin. An :class:`Evaluation` computes each when it is first read and keeps it;
pass the Evaluation (``GainsCheck.dynamics`` is one), not the pieces.

Routing by size, N·n_x (the one table; the solvers' own tuning stays with them):

- the Stein certificate and the steady-state covariance use the blocked solver of
  :mod:`~dse_engine.checks.stein` from BLOCKED_STEIN_STATES on, scipy's below (and where the blocked one declines);
- the stationary second moment with lost messages is a dense solve of (I − T) vec Σ = vec V, T formed
  ((N·n_x)² square), up to DENSE_MOMENT_STATES, and beyond by :class:`~dse_engine.checks.second_moment.
  SecondMoment` (GMRES on the block-diagonal spread, to its SOLVE_TOLERANCE); mean-square stability is
  ρ(T_p) < 1 either way, ρ(T_p) by :meth:`SecondMoment.spectral_radius` at every size;
- the loss margin, when asked for, up to MAX_LOSS_STATES (its search evaluates ρ(T_p) about ten times);
- a simulation's exact lossy MSE up to EXACT_LOSSY_STATES (a design's at every size).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property
from itertools import pairwise

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov
from scipy.optimize import brentq

from dse_engine.checks.markov_loss import MarkovLoss
from dse_engine.checks.second_moment import Radius, SecondMoment, noise_input
from dse_engine.checks.stein import solve_stein
from dse_engine.model.gains import Gains, GainsLike, as_gains, error_matrix
from dse_engine.model.loss_model import EdgeChains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

BLOCKED_STEIN_STATES = 200  # from this N·n_x on, the blocked Stein solver (5× faster at 1000)
DENSE_MOMENT_STATES = 30  # N·n_x up to which T is formed for the stationary lossy second moment (900 × 900)
MAX_LOSS_STATES = 400  # N·n_x above which no loss margin is computed (python benchmarks/loss_benchmark.py)
EXACT_LOSSY_STATES = 100  # N·n_x up to which a simulation computes the exact lossy MSE
MARGIN_TOLERANCE = 1e-3  # the loss margin's accuracy: the width of the bracket it ends with
GRID_POINTS = 4  # points on [0, bound] examined for the margin's first crossing, the bound included
# Brent's method narrows the margin's bracket to this fraction of the tolerance: it converges superlinearly where
# ρ(T_p) is smooth, so the paper's cases take as many evaluations as at the tolerance itself (5–9) and the margin
# reported is the stable end of a bracket a thousand times narrower.
NARROWING = 1e-3
BRENT_ROUNDS = 5  # rounds of Brent's method on the margin's bracket (more than one only where ρ(T_p) wiggles)

# Why there is no exact lossy MSE (:meth:`Evaluation.lossy_mse`)
UNCONVERGED_RADIUS = "the spectral radius of the second-moment map did not converge"
NOT_MEAN_SQUARE_STABLE = "not mean-square stable with these loss probabilities"
UNCONVERGED_MOMENT = "the stationary second moment did not converge"


def spectral_radius(S: Matrix) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(S)))) if S.size else 0.0


def lyapunov_certificate(S: Matrix) -> Matrix | None:
    """X solving SᵀXS − X = −I (symmetrised), or None when the solver cannot produce one."""
    try:
        with warnings.catch_warnings():
            # Ill-conditioning is judged by lyapunov_decrease, not by a warning.
            warnings.simplefilter("ignore", LinAlgWarning)
            X = solve_stein(S, np.eye(S.shape[0])) if S.shape[0] >= BLOCKED_STEIN_STATES else None
            if X is None:  # small, or the blocked solver declined: scipy's own
                X = solve_discrete_lyapunov(S.T, np.eye(S.shape[0]))
    except (np.linalg.LinAlgError, ValueError):
        return None
    X = (X + X.T) / 2
    return X if np.all(np.isfinite(X)) else None


def noise_covariance(problem: Problem, gains: Gains, noise: Noise | None = None) -> Matrix:
    """V = (1⊗I) Σ_w (1⊗I)ᵀ + blkdiag(L_i Σ_i L_iᵀ), the covariance of the noise driving e (``noise``: the
    covariances, problem.noise by default)."""
    noise = problem.noise if noise is None else noise
    N, n = problem.n_nodes, problem.n_states
    V = np.kron(np.ones((N, N)), noise.process)
    for i, (gain, sigma) in enumerate(zip(gains.L, noise.measurement, strict=True)):
        V[i * n : (i + 1) * n, i * n : (i + 1) * n] += gain @ sigma @ gain.T
    return V


def steady_state_covariance(S: Matrix, V: Matrix, radius: float | None = None) -> Matrix | None:
    """Σ_e with Σ_e = S Σ_e Sᵀ + V (requires ρ(S) < 1; ``radius`` is ρ(S) if known); None when it cannot be computed."""
    if not (spectral_radius(S) if radius is None else radius) < 1:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        covariance = solve_stein(S.T, V) if S.shape[0] >= BLOCKED_STEIN_STATES else None
        if covariance is None:  # small, or the blocked solver declined: scipy's own
            covariance = solve_discrete_lyapunov(S, V)
    covariance = (covariance + covariance.T) / 2
    return covariance if np.all(np.isfinite(covariance)) else None


def in_degrees(problem: Problem) -> np.ndarray:
    degrees = np.zeros(problem.n_nodes, dtype=int)
    for _, target in problem.edges:
        degrees[target] += 1
    return degrees


def block_traces(problem: Problem, sigma: Matrix) -> Matrix:
    """tr of node i's diagonal block of ``sigma``, per node: E‖x − x̂_i‖² when ``sigma`` is the error's."""
    n = problem.n_states
    return np.array([np.trace(sigma[i * n : (i + 1) * n, i * n : (i + 1) * n]) for i in range(problem.n_nodes)])


@dataclass(frozen=True)
class Margin:
    """The loss margin, or None with the reason in ``note``; ``note`` may also qualify a value."""

    value: float | None
    note: str | None = None
    evaluations: int = 0  # spectral radii of T computed


class _Unconverged(Exception):
    """ρ(T_p) did not converge at ``p``: the margin search stops."""

    def __init__(self, p: float):
        self.p = p


class Evaluation:
    """The figures of ``gains`` for ``problem``, each computed when first read and kept.

    Figures that depend on a choice (a rate, noise covariances, loss probabilities, a tolerance) are kept per
    choice; ``noise`` None means problem.noise and ``loss`` None options.link_loss (:attr:`Problem.link_loss`).
    """

    def __init__(self, problem: Problem, gains: GainsLike):
        self.problem = problem
        self.gains = as_gains(problem, gains)
        self._steins: dict[float | None, Matrix | None] = {}
        self._covariances: dict[Noise, Matrix | None] = {}  # Noise compares by identity
        self._radii: dict[bytes, Radius] = {}
        self._lossy: dict[tuple[bytes, Noise | None], tuple[Matrix | None, str | None]] = {}
        self._margins: dict[float, Margin] = {}
        self._markov: dict[int, tuple[EdgeChains, MarkovLoss]] = {}

    @cached_property
    def S(self) -> Matrix:
        """The error matrix S = W⊗A + LC − M̄, from the gains alone."""
        return error_matrix(self.problem, self.gains)

    @cached_property
    def spectral_radius(self) -> float:
        """ρ(S)."""
        return spectral_radius(self.S)

    def of(self, gains: Gains) -> bool:
        """Whether these are the figures of ``gains``: the same object or entrywise the same matrices."""
        mine = self.gains
        return gains is mine or all(
            np.array_equal(a, b) for a, b in zip((gains.W, *gains.L, *gains.M), (mine.W, *mine.L, *mine.M), strict=True)
        )

    def stein(self, rate: float | None = None) -> Matrix | None:
        """X with X − (S/rate)ᵀX(S/rate) = I (S itself without a rate), symmetrised; None if not solvable."""
        if rate not in self._steins:
            self._steins[rate] = lyapunov_certificate(self.S if rate is None else self.S / rate)
        return self._steins[rate]

    def covariance(self, noise: Noise | None = None) -> Matrix | None:
        """The steady-state error covariance Σ_e = S Σ_e Sᵀ + V without lost messages; None when ρ(S) ≥ 1 or
        it cannot be computed. Requires noise."""
        noise = self.problem.noise if noise is None else noise
        if noise not in self._covariances:
            V = noise_covariance(self.problem, self.gains, noise)
            self._covariances[noise] = steady_state_covariance(self.S, V, self.spectral_radius)
        return self._covariances[noise]

    def node_mse(self, noise: Noise | None = None) -> Matrix | None:
        """E‖x − x̂_i‖² per node in steady state without lost messages (zero without noise); None if ρ(S) ≥ 1."""
        if not self.spectral_radius < 1:
            return None
        if (self.problem.noise if noise is None else noise) is None:
            return np.zeros(self.problem.n_nodes)
        covariance = self.covariance(noise)
        return None if covariance is None else block_traces(self.problem, covariance)

    @property
    def steady_state_mse(self) -> dict[str, float] | None:
        """performance.steady_state_mse: per node id, under problem.noise; None without noise or when unstable."""
        if self.problem.noise is None:
            return None
        values = self.node_mse()
        return None if values is None else dict(zip(self.problem.node_ids, map(float, values), strict=True))

    @cached_property
    def moment(self) -> SecondMoment:
        """The second-moment map of these gains with lost messages, applied without forming it."""
        return SecondMoment(self.problem, self.S)

    def _loss(self, loss: Matrix | None) -> Matrix:
        return self.problem.link_loss if loss is None else np.asarray(loss, dtype=float)

    def mean_square(self, loss: Matrix | None = None, start: Matrix | None = None) -> Radius:
        """ρ(T_p) at ``loss`` (one probability per edge) and its eigenvector; ``start`` warms up ARPACK."""
        loss = self._loss(loss)
        key = loss.tobytes()
        if key not in self._radii:
            self._radii[key] = self.moment.spectral_radius(loss, start)
        return self._radii[key]

    @property
    def mean_square_radius(self) -> float | None:
        """At options.link_loss, exact (from the gains alone): ρ(T_p), or with bursty loss ρ of the Markov jump
        system's second-moment map (:meth:`markov`); mean-square stable iff below 1. None if it did not converge
        (or, bursty, the Markov analysis is beyond its size: :meth:`loss_radius` says why)."""
        return self.loss_radius()[0]

    def markov(self, chains: EdgeChains | None = None) -> MarkovLoss:
        """The Markov jump error system under ``chains`` (options.link_loss's by default)."""
        chains = self.problem.link_chains if chains is None else chains
        if id(chains) not in self._markov:  # the chains are kept with it, so the id stays theirs
            self._markov[id(chains)] = (chains, MarkovLoss(self.moment, chains))
        return self._markov[id(chains)][1]

    def loss_radius(self, chains: EdgeChains | None = None) -> tuple[float | None, str | None]:
        """The exact mean-square spectral radius under ``chains`` (options.link_loss's by default): the Markov
        one when some lossy edge has memory, else ρ(T_p) at the chains' loss probabilities; or None and why."""
        chains = self.problem.link_chains if chains is None else chains
        if chains.has_memory:
            radius = self.markov(chains).radius()
            return radius.value, radius.reason
        value = self.mean_square(chains.mean_loss).value
        return value, None if value is not None else UNCONVERGED_RADIUS

    def lossy_mse(
        self, loss: Matrix | EdgeChains | None = None, noise: Noise | None = None
    ) -> tuple[Matrix | None, str | None]:
        """E‖x − x̂_i‖² per node in steady state with loss ``loss`` (loss probabilities, or chains; None:
        options.link_loss) (zero without noise), and None; or None and why not (UNCONVERGED_RADIUS,
        NOT_MEAN_SQUARE_STABLE, UNCONVERGED_MOMENT, or the Markov analysis's reason)."""
        if loss is None and self.problem.link_chains is not None:
            loss = self.problem.link_chains
        if isinstance(loss, EdgeChains):
            if loss.has_memory:
                return self._markov_mse(loss, noise)
            loss = loss.mean_loss
        loss = self._loss(loss)
        noise = self.problem.noise if noise is None else noise
        key = (loss.tobytes(), noise)
        if key not in self._lossy:
            self._lossy[key] = self._stationary(loss, noise)
        return self._lossy[key]

    def _stationary(self, loss: Matrix, noise: Noise | None) -> tuple[Matrix | None, str | None]:
        radius = self.mean_square(loss).value
        if radius is None:
            return None, UNCONVERGED_RADIUS
        if not radius < 1:
            return None, NOT_MEAN_SQUARE_STABLE
        if noise is None:
            return np.zeros(self.problem.n_nodes), None
        V = noise_input(self.problem, self.gains, noise)
        d = self.problem.stacked_states
        if d <= DENSE_MOMENT_STATES:
            T = self.moment.formed(loss)
            sigma = np.linalg.solve(np.eye(d * d) - T, V.reshape(-1)).reshape(d, d)
        else:
            sigma = self.moment.stationary(loss, V)
            if sigma is None:
                return None, UNCONVERGED_MOMENT
        return block_traces(self.problem, sigma), None

    def _markov_mse(self, chains: EdgeChains, noise: Noise | None) -> tuple[Matrix | None, str | None]:
        noise = self.problem.noise if noise is None else noise
        radius = self.markov(chains).radius()
        if radius.value is not None and radius.value < 1 and noise is None:
            return np.zeros(self.problem.n_nodes), None
        if radius.value is not None and not radius.value < 1:
            return None, NOT_MEAN_SQUARE_STABLE
        if radius.value is None:
            return None, radius.reason
        sigma, reason = self.markov(chains).covariance(noise_input(self.problem, self.gains, noise))
        return (None, reason) if sigma is None else (block_traces(self.problem, sigma), None)

    @cached_property
    def loss_bound(self) -> float:
        """min_i ρ(A + L_iC_i)^(−2/|N_i|), capped at 1: the loss floor's argument for these gains (≤ loss_floor)."""
        bound = 1.0
        for L, C, degree in zip(self.gains.L, self.problem.C, in_degrees(self.problem), strict=True):
            radius = spectral_radius(self.problem.A + L @ C)
            if degree > 0 and radius >= 1:
                bound = min(bound, radius ** (-2.0 / degree))
        return bound

    def loss_margin(self, tolerance: float = MARGIN_TOLERANCE) -> Margin:
        """The largest uniform loss probability p with mean-square stable errors on all of [0, p], to
        ``tolerance`` (:mod:`~dse_engine.checks.loss`); None (with a note) when the errors are not stable without
        loss or ρ(T_p) did not converge. Computed at any size: the size limit is the caller's."""
        if tolerance not in self._margins:
            self._margins[tolerance] = self._margin(tolerance)
        return self._margins[tolerance]

    def _margin(self, tolerance: float) -> Margin:
        if not self.spectral_radius < 1:
            return Margin(None, "the errors are not stable without loss (ρ(S) ≥ 1); loss_margin is null")
        edges = len(self.problem.edges)
        if edges == 0:
            return Margin(1.0)
        seen = {0.0: self.spectral_radius**2 - 1}  # ρ(T_0) = ρ(S)²: p ↦ ρ(T_p) − 1
        warm: list[Matrix | None] = [None]

        def excess(p: float) -> float:
            if p not in seen:
                radius = self.mean_square(np.full(edges, p), warm[0])
                if radius.value is None:
                    raise _Unconverged(p)
                warm[0] = radius.vector if radius.vector is not None else warm[0]
                seen[p] = radius.value - 1
            return seen[p]

        bound = self.loss_bound
        try:
            # the first crossing from 0 on a grid up to the gains' bound (unstable there when below 1)
            hi = next((p for p in (bound * k / GRID_POINTS for k in range(1, GRID_POINTS + 1)) if excess(p) >= 0), None)
            if hi is None:
                return Margin(1.0, _monotone_note(seen), len(seen) - 1)
            lo = max(p for p in seen if p < hi)
            for _ in range(BRENT_ROUNDS):
                # Brent's method ends on two evaluated points of opposite sign less than xtol apart; the bracket
                # is then the last stable point below the first unstable one from lo (a second round only if
                # ρ(T_p) crosses 1 more than once in the bracket and that one is wider than the tolerance)
                brentq(excess, lo, hi, xtol=tolerance * NARROWING)
                hi = min(p for p, value in seen.items() if p >= lo and value >= 0)
                lo = max(p for p, value in seen.items() if lo <= p < hi and value < 0)
                if hi - lo <= tolerance:
                    break
        except _Unconverged as failed:
            note = f"{UNCONVERGED_RADIUS} at p = {failed.p:.3g}; loss_margin is null"
            return Margin(None, note, len(seen) - 1)
        return Margin(float(lo), _monotone_note(seen), len(seen) - 1)


def _monotone_note(seen: dict[float, float]) -> str | None:
    values = [value for _, value in sorted(seen.items())]
    if all(b >= a - 1e-9 * (1 + abs(a)) for a, b in pairwise(values)):
        return None
    return (
        "ρ of the second-moment map does not increase with the loss probability on the points examined;"
        " loss_margin is the first crossing from p = 0"
    )


def evaluate(problem: Problem, gains: GainsLike | Evaluation) -> Evaluation:
    """``gains``' Evaluation: ``gains`` itself when it is one (its figures are reused), else a new one."""
    return gains if isinstance(gains, Evaluation) else Evaluation(problem, gains)
