"""The information floor: the least steady-state MSE any estimator with the observer's timing can reach at a node.

In eq. (observer), x̂_i(t+1) is computed from y_i(t) and the neighbours' x̂_j(t), one message per edge per
step. So x̂_i(t) depends on y_j(τ) only for τ ≤ t − 1 − d(j, i), with d(j, i) the directed hop distance from
j to i in the communication graph (d(i, i) = 0; a sensor that cannot reach i does not count). Whatever node i
does with that information, linear or not,

    E‖x(t) − x̂_i(t)‖² ≥ tr Cov(x(t) | y_j(τ), τ ≤ t − 1 − d(j, i)),

and with Gaussian noise the conditional mean attains it. That covariance is the top-left block of the
steady-state Kalman predictor of the plant augmented with its delayed copies x(t−1), …, x(t−D), D = max d(j, i),
in which sensor j sees copy d(j, i). It is computed here without the augmented Riccati equation, of size
n·(D + 1): at s = t − 1 − D every sensor is known up to s, so the prior of x(s) is the centralised predictor's P
(of the sensors that reach i, one n×n DARE); then for k = 0, …, D a Kalman update at step s + k with the sensors
of d(j, i) ≤ D − k and a prediction to s + k + 1 give Cov(x(t) | those measurements) exactly (the Kalman filter
with a time-varying sensor set). With d ≡ 0 it is the centralised predictor of :mod:`dse_engine.checks.kalman`.
Derivation and timing: ``docs/information_floor.md``.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import numpy as np

from dse_engine.checks.kalman import KalmanError, steady_state_predictor
from dse_engine.model import graph
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

# Largest Σ_i (D_i + 1), the Kalman steps of every node together (D_i: node i's largest hop distance to a
# sensor), for which the floor is computed: 10⁴ steps take 0.5–3 s. Above it the floor is null.
MAX_FLOOR_STEPS = 20_000

_FloorKey = tuple[Noise, int, tuple[int, ...] | None]  # noise, hops saved, link delays
_cache: weakref.WeakKeyDictionary[Problem, dict[_FloorKey, dict[str, float]]] = weakref.WeakKeyDictionary()


class InformationFloorError(ValueError):
    """The floor cannot be computed for this problem: no noise, too many steps, or no finite floor at some node."""


def hop_distances(problem: Problem, link_delay: Sequence[int] | None = None) -> list[dict[int, int]]:
    """For each node i, {j: d(j, i)} over the nodes j that reach i along directed edges (i itself at 0).

    With ``link_delay`` (steps per edge of ``problem.edges``) an edge counts 1 + its delay: a message that
    arrives d steps late carries what its sender knew d steps earlier.
    """
    if link_delay is None or not any(link_delay):
        return graph.hop_distances(problem.n_nodes, problem.edges)
    return graph.hop_distances(problem.n_nodes, problem.edges, [1 + int(d) for d in link_delay])


def information_matrix(C: Matrix, sigma: Matrix) -> Matrix:
    """C_jᵀ Σ_j⁻¹ C_j, what sensor j adds to the inverse covariance; :class:`KalmanError` if Σ_j is singular."""
    if C.shape[0] == 0:
        return np.zeros((C.shape[1], C.shape[1]))
    if np.linalg.eigvalsh(sigma)[0] <= 0:
        raise KalmanError("a measurement noise covariance is singular; the Kalman filter needs Σ_j ≻ 0")
    U = C.T @ np.linalg.solve(sigma, C)
    return (U + U.T) / 2


def _factor(U: Matrix) -> Matrix:
    """H with HᵀH = U and at most n rows: a measurement with unit noise that carries the same information."""
    values, vectors = np.linalg.eigh(U)
    keep = values > U.shape[0] * np.finfo(float).eps * max(values[-1], 0.0)
    return np.sqrt(values[keep])[:, None] * vectors[:, keep].T


def centralized_prior(A: Matrix, information: Matrix, process: Matrix) -> Matrix:
    """P of the centralised predictor whose sensors sum to Σ_j C_jᵀΣ_j⁻¹C_j = ``information``.

    Raises :class:`KalmanError` when it does not exist.
    """
    H = _factor(information)
    return steady_state_predictor(A, H, process, np.eye(H.shape[0])).error_covariance


def delayed_prediction(
    A: Matrix, prior: Matrix, informations: Sequence[Matrix], delays: Sequence[int], process: Matrix
) -> Matrix:
    """Cov(x(t) | y_j(τ), τ ≤ t − 1 − delays[j]) in steady state, for x(t+1) = A x(t) + w, y_j = C_j x + v_j.

    Parameters
    ----------
    A : (n, n) array
    prior : (n, n) array, the centralised predictor's P of these sensors (:func:`centralized_prior`)
    informations : sequence of (n, n) arrays, C_jᵀ Σ_j⁻¹ C_j of each sensor that counts
    delays : sequence of int ≥ 0, one per sensor: its hops to the estimating node
    process : (n, n) array, Σ_w
    """
    n = A.shape[0]
    depth = max(delays, default=0)
    known = np.zeros((depth + 1, n, n))  # known[d]: the information of the sensors with delay ≤ d
    for U, delay in zip(informations, delays, strict=True):
        known[delay] += U
    known = np.cumsum(known, axis=0)
    P = prior
    for k in range(depth + 1):
        H = _factor(known[depth - k])
        if H.shape[0]:
            K = np.linalg.solve(H @ P @ H.T + np.eye(H.shape[0]), H @ P).T
            J = np.eye(n) - K @ H
            P = J @ P @ J.T + K @ K.T  # Joseph form: symmetric and positive semidefinite in floating point
        P = A @ P @ A.T + process
        P = (P + P.T) / 2
    return P


def information_floor_mse(
    problem: Problem, noise: Noise | None = None, *, hops_saved: int = 0, link_delay: Sequence[int] | None = None
) -> dict[str, float]:
    """Per node i, the least steady-state E‖x(t) − x̂_i(t)‖² of any estimator with the observer's timing.

    Node i knows y_j(τ) for τ ≤ t − 1 − max(d(j, i) − hops_saved, 0). ``hops_saved = 0`` is eq. (observer)'s
    timing; ``hops_saved = 1`` is that of a scheme that forwards a measurement in the step it is taken (the
    Kalman consensus filter). ``link_delay``: steps per edge of ``problem.edges`` by which messages arrive late,
    added to the hop distances (:func:`hop_distances`). ``noise``: the covariances, ``problem.noise`` by default.
    Cached per problem, noise and delays.

    Raises
    ------
    InformationFloorError
        Without noise; above :data:`MAX_FLOOR_STEPS`; when the floor does not exist at some node
        (the sensors that reach it cannot detect an unstable mode of A, or one of them is noise-free).
    """
    noise = problem.noise if noise is None else noise
    if noise is None:
        raise InformationFloorError("the information floor needs noise (options.noise)")
    delays = tuple(int(d) for d in link_delay) if link_delay is not None and any(link_delay) else None
    cached = _cache.setdefault(problem, {})
    if (noise, hops_saved, delays) not in cached:
        cached[noise, hops_saved, delays] = _floor(problem, noise, hops_saved, delays)
    return dict(cached[noise, hops_saved, delays])


def _floor(problem: Problem, noise: Noise, hops_saved: int, link_delay: tuple[int, ...] | None) -> dict[str, float]:
    n = problem.n_states
    floor = {}
    try:
        informations = [information_matrix(c, sigma) for c, sigma in zip(problem.C, noise.measurement, strict=True)]
    except KalmanError as error:
        raise InformationFloorError(f"no finite floor: {error}") from None
    distances = hop_distances(problem, link_delay)
    steps = sum(max(reach.values()) + 1 for reach in distances)
    if steps > MAX_FLOOR_STEPS:
        raise InformationFloorError(
            f"the floor needs {steps} Kalman steps over all nodes (Σ_i of 1 + the largest hop distance to node i),"
            f" above the limit of {MAX_FLOOR_STEPS}"
        )
    priors: dict[tuple[int, ...], Matrix] = {}  # one DARE per set of sensors that reach a node
    for i, reach in enumerate(distances):
        sensors = tuple(sorted(j for j in reach if problem.C[j].shape[0] > 0))
        if sensors not in priors:
            try:
                total = sum((informations[j] for j in sensors), np.zeros((n, n)))
                priors[sensors] = centralized_prior(problem.A, total, noise.process)
            except KalmanError as error:
                raise InformationFloorError(f"node '{problem.node_ids[i]}' has no finite floor: {error}") from None
        delays = [max(reach[j] - hops_saved, 0) for j in sensors]
        P = delayed_prediction(problem.A, priors[sensors], [informations[j] for j in sensors], delays, noise.process)
        floor[problem.node_ids[i]] = float(np.trace(P))
    return floor
