"""Random delays: edge j → i delivers, at each step, a message d steps old, d drawn afresh from the edge's law.

At step t node i uses A^d x̂_j(t − d) (as :mod:`dse_engine.checks.delays`) with d = d_k(t) ~ p_k on {0, …, D_k},
the d_k(t) independent across edges and steps and of the noise (i.i.d. random delays, the model of networked
control's random-delay analyses). With one step's delays δ the error is z(t+1) = Z(δ) z(t) + G ξ(t) on the
augmented state of :mod:`dse_engine.checks.delays` at depth D = max_k D_k, and Z is affine in each edge's delay
separately: Z(δ) = Z_0 + Σ_k E_k(δ_k), E_k(0) = 0, E_k(d) changing block row i of edge j → i only. δ(t) is
independent of z(t), so Σ(t) = E[z zᵀ] follows

    Σ(t+1) = Z̄ Σ Z̄ᵀ + Σ_k Σ_d p_kd F_kd Σ F_kdᵀ + G Ψ Gᵀ,    Z̄ = Z_0 + Σ_k Σ_d p_kd E_k(d),  F_kd = E_k(d) − Ē_k

(the cross terms vanish: the edges are independent and each F_k has mean 0), a positive linear map T of Σ: the
errors are mean-square stable iff ρ(T) < 1, and the e(t) block of the stationary Σ = T(Σ) + GΨGᵀ is the exact
MSE. A law with a single delay has F = 0 and is the deterministic delayed system. T is a one-mode
:class:`~dse_engine.checks.markov_loss.JumpSecondMoment` (its dense and iterative solves), on matrices balanced by
a diagonal of powers of 2 (exact: gains of 10⁴ times A^d span many decades, see :mod:`dse_engine.checks.delays`),
computed up to MAX_RANDOM_DELAY_STATES states: each product with T costs (size)³, and ρ(T) and the certificate
take hundreds to thousands of them (measured on 2 cores shared with other jobs: 6–13 s at 114 states, 84–114 s
at 240; G_b with delays of up to 3 steps has 115).

The verdict is a certificate, not the eigenvalue: X solving X = T(X) + I with X ≻ 0 has X − T(X) = I ≻ 0, which
proves ρ(T) < 1 (T is positive), and ρ(T) < 1 gives X = Σ T^k(I) ≻ 0, so the test is exact; both eigenvalue
bounds are checked on the computed X beyond the rounding of its products (:func:`_certified`). An eigenvalue of
modulus ≥ 1 proves the opposite (ρ(T) is at least it), and no certificate is sought then. ρ(T) itself is
reported from ARPACK asked for RADIUS_EIGENVALUES eigenvalues: a delay mixes complex modes of Z whose squares
tie in modulus, and asked for one, ARPACK settled on a smaller one (G_b, every edge 0…3 steps late with
5/5/10/80 %: 1.8789 where the power iteration's growth is 1.883 and six eigenvalues give 1.8829).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse.linalg
from scipy.linalg import matrix_balance

from dse_engine.checks.delays import (
    DelayedErrorSystem,
    augmented_size,
    delayed_error_system,
)
from dse_engine.checks.evaluation import block_traces
from dse_engine.checks.markov_loss import DENSE_UNKNOWNS, JumpSecondMoment
from dse_engine.model.gains import GainsLike, as_gains
from dse_engine.model.link_delays import MAX_RANDOM_DELAY_STATES
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

RADIUS_EIGENVALUES = 6  # asked of ARPACK, with a basis of RADIUS_BASIS (module docstring)
RADIUS_BASIS = 40
RADIUS_TOLERANCE = 1e-9
RADIUS_RESTARTS = 300

DelayLaws = Sequence[Sequence[float]]  # per edge of problem.edges: the probabilities of 0, 1, …, D_k steps late


@dataclass(frozen=True, eq=False)
class RandomDelaySystem:
    """Z̄, the per-edge changes F_kd (block row i only) and G of the random delayed error system, balanced."""

    mean: Matrix  # Z̄ (balanced)
    changes: tuple[tuple[int, float, Matrix], ...]  # (first row of block i, p_kd, rows i of F_kd), balanced
    punctual: DelayedErrorSystem  # Z_0 and G, unbalanced
    scale: np.ndarray  # the balancing diagonal: z = scale · z_balanced
    n: int

    def spread(self, Q: Matrix) -> Matrix:
        """Σ_k Σ_d p_kd F_kd Q F_kdᵀ for Q of shape (..., D, D): block (i, i) only."""
        result = np.zeros_like(Q)
        for row, weight, rows in self.changes:
            block = slice(row, row + self.n)
            result[..., block, block] += weight * (rows @ Q @ rows.T)
        return result

    def noise_covariance(self, noise: Noise) -> Matrix:
        """G Ψ Gᵀ, balanced."""
        return self.punctual.noise_covariance(noise) / np.outer(self.scale, self.scale)

    def error_covariance(self, balanced: Matrix) -> Matrix:
        """The covariance of e(t) (N·n square) from a balanced second moment of z."""
        errors = self.punctual.error_states
        return balanced[:errors, :errors] * np.outer(self.scale[:errors], self.scale[:errors])

    def moment(self) -> JumpSecondMoment:
        """T as a one-mode jump second moment (no chain: the delays are drawn afresh every step)."""
        return JumpSecondMoment(self.mean[None], np.zeros((0, 2, 2)), np.zeros((0, 2)), self.spread)


def late_changes(problem: Problem, gains: GainsLike, laws: DelayLaws) -> tuple[DelayedErrorSystem, list[list[Matrix]]]:
    """The punctual system at depth D = max_k D_k and, per edge k, E_k(d) for d = 0, …, D_k (E_k(0) = 0)."""
    gains = as_gains(problem, gains)
    depth = max((len(law) - 1 for law in laws), default=0)
    edges = len(problem.edges)
    punctual = delayed_error_system(problem, gains, [0] * edges, depth)
    changes = [
        [
            delayed_error_system(problem, gains, [d if m == k else 0 for m in range(edges)], depth).transition
            - punctual.transition
            for d in range(len(law))
        ]
        for k, law in enumerate(laws)
    ]
    return punctual, changes


def random_delay_system(problem: Problem, gains: GainsLike, laws: DelayLaws) -> RandomDelaySystem:
    """The random delayed error system of ``gains`` under ``laws`` (module docstring)."""
    punctual, changes = late_changes(problem, gains, laws)
    n = problem.n_states
    mean, raw = punctual.transition.copy(), []
    for (_, i), law, late in zip(problem.edges, laws, changes, strict=True):
        average = sum(p * change for p, change in zip(law, late, strict=True))
        mean += average
        rows = slice(i * n, (i + 1) * n)
        raw += [(i * n, p, (change - average)[rows]) for p, change in zip(law, late, strict=True) if p > 0]
    pattern = np.abs(mean)
    for row, _, rows in raw:
        pattern[row : row + n] += np.abs(rows)
    _, (scale, _) = matrix_balance(pattern, permute=False, separate=True)
    balanced = [(row, p, rows * scale[None, :] / scale[row : row + n, None]) for row, p, rows in raw]
    return RandomDelaySystem(mean * scale[None, :] / scale[:, None], tuple(balanced), punctual, scale, n)


@dataclass(frozen=True)
class RandomDelayFigures:
    """Mean-square stability and the exact stationary MSE of given gains under random delays."""

    augmented_states: int
    mean_square_radius: float | None  # ρ(T), as computed (module docstring)
    certified: bool  # X = T(X) + I with X ≻ 0 and X − T(X) ≻ 0 checked: ρ(T) < 1 proven
    node_mse: tuple[float, ...] | None  # E‖x − x̂_i‖² per node, stationary
    note: str | None  # why a figure is missing, or what the certificate and ρ say when they differ

    @property
    def stable(self) -> bool:
        """Mean-square stable: proven by the certificate, whatever the eigenvalue solver said."""
        return self.certified

    @property
    def steady_state_mse(self) -> float | None:
        return None if self.node_mse is None else float(sum(self.node_mse))


def random_delay_figures(
    problem: Problem, gains: GainsLike, laws: DelayLaws, noise: Noise | None = None
) -> RandomDelayFigures:
    """ρ(T), its certificate and the exact MSE (``noise``, problem.noise by default) of ``gains`` under
    random ``laws``."""
    depth = max((len(law) - 1 for law in laws), default=0)
    size = augmented_size(problem, [depth])
    if size > MAX_RANDOM_DELAY_STATES:
        note = (
            f"the delayed error system has {size} states; the figures of random delays are computed up to"
            f" {MAX_RANDOM_DELAY_STATES}"
        )
        return RandomDelayFigures(size, None, False, None, note)
    system = random_delay_system(problem, gains, laws)
    moment = system.moment()
    radius = mean_square_radius(moment)
    # an eigenvalue of modulus ≥ 1 proves instability (ρ is at least it): no certificate to seek then
    certified = (radius is None or radius < 1) and _certified(system, moment)
    if not certified:
        if radius is not None and radius < 1:
            note = (
                f"ρ = {radius:.6g} < 1 for the second-moment map as computed, but X = T(X) + I gave no X ≻ 0 that"
                " proves it in floating point: not certified mean-square stable"
            )
        elif radius is None:
            note = "neither the spectral radius of the second-moment map nor its certificate X = T(X) + I converged"
        else:
            note = f"not mean-square stable under these delays: ρ = {radius:.6g} ≥ 1 for the second-moment map"
        return RandomDelayFigures(size, radius, False, None, note)
    note = None
    if radius is None or not radius < 1:
        shown = "did not converge" if radius is None else f"gave {radius:.6g}"
        note = f"mean-square stable by the certificate X = T(X) + I ≻ 0; the eigenvalue solver {shown}"
    noise = problem.noise if noise is None else noise
    if noise is None:
        return RandomDelayFigures(size, radius, True, None, note or "no noise model: give options.noise for the MSE")
    stationary = moment.stationary(system.noise_covariance(noise))
    if stationary is None:
        return RandomDelayFigures(size, radius, True, None, "the stationary second moment did not converge")
    sigma = system.error_covariance(stationary[0])
    return RandomDelayFigures(size, radius, True, tuple(float(v) for v in block_traces(problem, sigma)), note)


def mean_square_radius(moment: JumpSecondMoment) -> float | None:
    """ρ(T): the formed map's eigenvalues where it is small, else ARPACK asked for RADIUS_EIGENVALUES of them."""
    if moment.unknowns <= DENSE_UNKNOWNS:
        return moment.radius().value
    size = moment.D * moment.D

    def apply(v: np.ndarray) -> np.ndarray:
        Y = moment.apply(v.reshape(1, moment.D, moment.D))[0]
        return ((Y + Y.T) / 2).ravel()

    operator = scipy.sparse.linalg.LinearOperator((size, size), matvec=apply, dtype=float)
    try:
        values = scipy.sparse.linalg.eigs(
            operator,
            k=RADIUS_EIGENVALUES,
            which="LM",
            v0=np.eye(moment.D).ravel(),
            tol=RADIUS_TOLERANCE,
            ncv=RADIUS_BASIS,
            maxiter=RADIUS_RESTARTS,
            return_eigenvectors=False,
        )
    except scipy.sparse.linalg.ArpackError:
        return None
    return float(np.max(np.abs(values)))


def _certified(system: RandomDelaySystem, moment: JumpSecondMoment) -> bool:
    """Whether X = T(X) + I has X ≻ 0 with X − T(X) ≻ 0 beyond rounding, which proves ρ(T) < 1.

    The computed X − T(X) differs from the exact one by at most the rounding of the products, entrywise
    γ_{2D}·(|Z̄||X||Z̄|ᵀ + Σ p|F||X||F|ᵀ) plus that of the difference, so its Frobenius norm bounds the shift of
    every eigenvalue (Weyl); the eigenvalue solver's own error is D·ε·‖·‖ more.
    """
    D = moment.D
    solved = moment.stationary(np.eye(D))
    if solved is None:
        return False
    X = (solved[0] + solved[0].T) / 2
    image = moment.apply(X[None])[0]
    decrease = X - (image + image.T) / 2
    absolute = replace(
        system, mean=np.abs(system.mean), changes=tuple((r, p, np.abs(rows)) for r, p, rows in system.changes)
    )
    eps = np.finfo(float).eps
    gamma = 2 * D * eps / (1 - 2 * D * eps)
    products = absolute.moment().apply(np.abs(X)[None])[0]
    allowance = (
        gamma * np.linalg.norm(products)
        + eps * (np.linalg.norm(X) + np.linalg.norm(image))
        + D * eps * (np.linalg.norm(X) + np.linalg.norm(decrease))
    )
    return bool(np.linalg.eigvalsh(X)[0] > allowance and np.linalg.eigvalsh(decrease)[0] > allowance)
