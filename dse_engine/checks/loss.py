"""How much message loss a design tolerates: the loss margin and the loss floor.

Loss model (:mod:`dse_engine.simulation.stochastic`): each message of each edge is
lost independently with probability p, and the receiver then uses its own
estimate in place of the sender's. The errors are mean-square stable iff the
spectral radius of the second-moment map T_p of :mod:`dse_engine.checks.second_moment`
is below 1.

Loss margin: the largest uniform p with ρ(T_q) < 1 for every q ∈ [0, p], to
MARGIN_TOLERANCE. ρ(T_0) = ρ(S)² (T_0 = S ⊗ S). ρ(T_p) need not increase with p
(gains designed for heavy loss can be unstable without it), so the search is on
the first crossing from 0: ρ is evaluated on a grid of GRID_POINTS points below the
upper bound, the first unstable one closes the bracket, and a safeguarded
secant (regula falsi, bisection when it stalls) narrows it; the stable end is
reported. A note says when ρ fell again between the points evaluated.

Loss floor (necessary, for any gains). Let node i have |N_i| in-edges and let λ,
|λ| ≥ 1, be a mode of A that (C_i, A) cannot detect: Av = λv, C_i v = 0. Then λ is
an eigenvalue of A + L_iC_i for every L_i; take a left eigenvector w of it. When
all |N_i| messages to node i are lost (probability p^|N_i|, independent of e(t)),
row i of S_θ is A + L_iC_i alone (the rows of W sum to 1), so z = wᴴe_i obeys
z⁺ = λz plus noise. Every other outcome adds a non-negative term, so

    E|z(t+1)|² ≥ p^|N_i| |λ|² E|z(t)|²,

and mean-square stability needs p^|N_i| |λ|² < 1, i.e. p < |λ|^(−2/|N_i|). Hence
loss_margin ≤ loss_floor = min over such (i, λ) of |λ|^(−2/|N_i|), capped at 1 (1 when
there is none). The same argument with every eigenvalue of the designed A + L_iC_i
gives a bound for these gains, min_i ρ(A + L_iC_i)^(−2/|N_i|) ≤ loss_floor, at which
the margin search starts (the bound itself is unstable). On the paper's G_b the
mode λ = 10 is seen by one node only, so loss_floor = 10⁻² for every design.

At options.link_loss (one probability per edge, :attr:`Problem.link_loss`) a design's
claims are re-checked here from its gains and Q, never taken from the solver: the
exact ρ(T_p) (:func:`mean_square_radius`, which decides the outcome through
:func:`mean_square_refusal`), the mean-square rate Q certifies
(:func:`certified_mean_square_rate`) and the lossy MSE bound it proves
(:func:`lossy_mse_bound`); see docs/lossy_design.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from dse_engine.checks.detectability import undetectable_modes
from dse_engine.checks.second_moment import Radius, SecondMoment, noise_input
from dse_engine.checks.verification import ROUNDING_SAFETY, spectral_radius
from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise
from dse_engine.model.problem import Problem

MARGIN_TOLERANCE = 1e-3  # the margin's accuracy: the bracket's width when the search stops
GRID_POINTS = 4  # points on [0, bound] examined for the first crossing, the bound included
MAX_LOSS_STATES = 400  # N·n_x above which performance() reports no margin: at 400 it took 5–9 s, the design 22–36 s


@dataclass(frozen=True)
class Margin:
    """The loss margin, or None with the reason in ``note``; ``note`` may also qualify a value."""

    value: float | None
    note: str | None = None
    evaluations: int = 0  # spectral radii of T computed


def in_degrees(problem: Problem) -> np.ndarray:
    degrees = np.zeros(problem.n_nodes, dtype=int)
    for _, target in problem.edges:
        degrees[target] += 1
    return degrees


def loss_floor(problem: Problem) -> float:
    """min over nodes i and unstable modes λ of A undetectable from (C_i, A) of |λ|^(−2/|N_i|), capped at 1.

    Nodes without in-edges are left out: no message of theirs can be lost.
    """
    floor = 1.0
    tolerance = problem.options.detectability_tolerance
    for C, degree in zip(problem.C, in_degrees(problem), strict=True):
        if degree == 0:
            continue
        for mode in undetectable_modes(problem.A, C, tolerance):
            floor = min(floor, abs(mode) ** (-2.0 / degree))
    return floor


def gains_loss_bound(problem: Problem, gains: Gains) -> float:
    """min_i ρ(A + L_iC_i)^(−2/|N_i|), capped at 1: the floor's argument for these gains (≤ loss_floor)."""
    bound = 1.0
    for L, C, degree in zip(gains.L, problem.C, in_degrees(problem), strict=True):
        radius = spectral_radius(problem.A + L @ C)
        if degree > 0 and radius >= 1:
            bound = min(bound, radius ** (-2.0 / degree))
    return bound


def loss_margin(
    problem: Problem,
    gains: Gains,
    S: Matrix | None = None,
    tolerance: float = MARGIN_TOLERANCE,
    radius: float | None = None,
) -> Margin:
    """The largest uniform loss probability p with mean-square stable errors on all of [0, p].

    ``S`` and ``radius``: the gains' error matrix and ρ(S), if already computed (the verification's). None
    (with a note) when the errors are not stable without loss or ρ(T) could not be computed.
    """
    moment = SecondMoment(problem, gains, S)
    if radius is None:
        radius = spectral_radius(moment.S)
    if not radius < 1:
        return Margin(None, "the errors are not stable without loss (ρ(S) ≥ 1); loss_margin is null")
    edges = len(problem.edges)
    if edges == 0:
        return Margin(1.0)
    evaluations = 0
    warm: Radius | None = None

    def excess(p: float) -> float | None:  # ρ(T_p) − 1
        nonlocal evaluations, warm
        evaluations += 1
        radius = moment.spectral_radius(np.full(edges, p), None if warm is None else warm.vector)
        if radius.value is None:
            return None
        warm = radius if radius.vector is not None else warm
        return radius.value - 1

    bound = gains_loss_bound(problem, gains)
    grid = [bound * k / GRID_POINTS for k in range(1, GRID_POINTS + 1)]
    lo, f_lo = 0.0, radius**2 - 1
    seen = [(lo, f_lo)]
    for p in grid:
        value = excess(p)  # at the gains' bound, when below 1, T is unstable by the floor's argument
        if value is None:
            return _unconverged(p, evaluations)
        seen.append((p, value))
        if value >= 0:
            hi, f_hi = p, value
            break
        lo, f_lo = p, value
    else:
        return Margin(1.0, _monotone_note(seen), evaluations)
    found = _narrow(excess, lo, f_lo, hi, f_hi, tolerance, seen)
    if found is None:
        return _unconverged(None, evaluations)
    return Margin(float(found), _monotone_note(seen), evaluations)


def _narrow(
    excess: Callable[[float], float | None],
    lo: float,
    f_lo: float,
    hi: float,
    f_hi: float,
    tolerance: float,
    seen: list[tuple[float, float]],
) -> float | None:
    """The stable end of a bracket [lo, hi] of ρ(T) = 1 narrowed to ``tolerance``: regula falsi, then bisection.

    After each secant point the other side is probed one tolerance away, so a bracket
    closes in a few steps where ρ(T_p) is smooth; a step that shrinks it by less than
    half falls back to bisection.
    """
    bracket = [lo, f_lo, hi, f_hi]

    def move(point: float) -> float | None:
        """ρ(T) − 1 at ``point``, recorded, and the end of the bracket on its side moved there."""
        value = excess(point)
        if value is not None:
            seen.append((point, value))
            bracket[0:2] = (point, value) if value < 0 else bracket[0:2]
            bracket[2:4] = (point, value) if value >= 0 else bracket[2:4]
        return value

    while bracket[2] - bracket[0] > tolerance:
        lo, f_lo, hi, f_hi = bracket
        width = hi - lo
        secant = lo + (hi - lo) * (-f_lo) / (f_hi - f_lo) if f_hi > f_lo else (lo + hi) / 2
        guard = min(tolerance, width) / 8  # keeps the secant point inside the bracket
        p = min(max(secant, lo + guard), hi - guard)
        value = move(p)
        if value is None:
            return None
        probe = min(p + tolerance / 2, hi) if value < 0 else max(p - tolerance / 2, lo)
        if bracket[2] - bracket[0] > tolerance and bracket[0] < probe < bracket[2] and move(probe) is None:
            return None
        wide = bracket[2] - bracket[0] > max(width / 2, tolerance)  # the secant gained too little: bisect
        if wide and move((bracket[0] + bracket[2]) / 2) is None:
            return None
    return bracket[0]


def _monotone_note(seen: list[tuple[float, float]]) -> str | None:
    values = [value for _, value in sorted(seen)]
    if all(b >= a - 1e-9 * (1 + abs(a)) for a, b in pairwise(values)):
        return None
    return (
        "ρ of the second-moment map does not increase with the loss probability on the points examined;"
        " loss_margin is the first crossing from p = 0"
    )


def _unconverged(p: float | None, evaluations: int) -> Margin:
    where = "" if p is None else f" at p = {p:.3g}"
    return Margin(
        None, f"the spectral radius of the second-moment map did not converge{where}; loss_margin is null", evaluations
    )


def lossy_mse(
    problem: Problem,
    gains: Gains,
    loss: Matrix,
    S: Matrix | None = None,
    radius: float | None = None,
    noise: Noise | None = None,
) -> tuple[Matrix | None, str | None]:
    """E‖x − x̂_i‖² per node under ``noise`` (None: problem.noise) with edge k's messages lost with probability
    ``loss[k]``.

    ``radius``: ρ(T) at ``loss`` if already computed. Returns the values and None, or None and the reason.
    """
    noise = problem.noise if noise is None else noise
    if noise is None:
        return None, "no noise is given; lossy_steady_state_mse is null"
    n, N = problem.n_states, problem.n_nodes
    moment = SecondMoment(problem, gains, S)
    loss = np.asarray(loss, dtype=float)
    if radius is None:
        radius = moment.spectral_radius(loss).value
    if radius is None:
        return None, "the spectral radius of the second-moment map did not converge; lossy_steady_state_mse is null"
    if not radius < 1:
        return None, "not mean-square stable at options.link_loss; lossy_steady_state_mse is null"
    sigma = moment.stationary(loss, noise_input(problem, gains, noise))
    if sigma is None:
        return None, "the stationary second moment did not converge; lossy_steady_state_mse is null"
    return np.array([np.trace(sigma[i * n : (i + 1) * n, i * n : (i + 1) * n]) for i in range(N)]), None


def mean_square_radius(problem: Problem, gains: Gains, S: Matrix | None = None) -> float | None:
    """ρ(T_p) at the problem's options.link_loss, exact (from the gains alone); None if it did not converge."""
    return SecondMoment(problem, gains, S).spectral_radius(problem.link_loss).value


def mean_square_refusal(
    problem: Problem, gains: Gains, S: Matrix | None = None, radius: float | None = None
) -> str | None:
    """Why these gains are not mean-square stable at options.link_loss (by the exact test); None when they are
    or when the problem loses no message. ``radius``: their ρ(T_p) if already computed."""
    if not problem.loses_messages:
        return None
    if radius is None:
        radius = mean_square_radius(problem, gains, S)
    if radius is None:
        return "the spectral radius of their second-moment map did not converge, so mean-square stability is unproven"
    if not radius < 1:
        return f"they are not mean-square stable at options.link_loss: ρ(T_p) = {radius:.6g} ≥ 1"
    return None


def mean_square_decrease(problem: Problem, gains: Gains, Q: Matrix, S: Matrix | None = None) -> tuple[Matrix, float]:
    """T*(Q) = S̄ᵀQS̄ + Σ_k p_k(1 − p_k) G_kᵀQG_k at options.link_loss and a bound on its rounding error."""
    moment = SecondMoment(problem, gains, S)
    loss = problem.link_loss
    Q = (Q + Q.T) / 2
    image = moment.adjoint(Q, loss)
    weights = loss * (1 - loss)
    spread = 4 * sum(w * np.linalg.norm(K, 2) ** 2 for w, K in zip(weights, moment.couplings, strict=True))
    scale = np.linalg.norm(Q, 2) * (1 + np.linalg.norm(moment.mean(loss), 2) ** 2 + spread)
    return image, ROUNDING_SAFETY * moment.size * np.finfo(float).eps * scale


def certified_mean_square_rate(problem: Problem, gains: Gains, Q: Matrix, S: Matrix | None = None) -> float | None:
    """The smallest λ with T*(Q) ⪯ λ²Q at options.link_loss, recomputed from Q and the gains; None when Q is not
    positive definite. It proves E‖e(t)‖² ≤ c·λ^{2t}: ρ(T_p) ≤ λ².

    With Q = RᵀR, R⁻ᵀT*(Q)R⁻¹ = BᵀB for B = [R S̄ R⁻¹; √c_k L_iᵀK_k(E_i − E_j)ᵀR⁻¹ per lossy edge k = j → i]
    (Q_ii = L_iL_iᵀ), so λ = ‖B‖₂, with the rounding allowance of
    :func:`~dse_engine.checks.verification.certified_rate`.
    """
    Q = (Q + Q.T) / 2
    try:
        R = np.linalg.cholesky(Q).T  # Q = RᵀR
    except np.linalg.LinAlgError:
        return None
    moment = SecondMoment(problem, gains, S)
    loss, n = problem.link_loss, problem.n_states

    def right_inverse(X: Matrix) -> Matrix:  # X R⁻¹
        return np.linalg.solve(R.T, X.T).T

    rows = [R @ right_inverse(moment.mean(loss))]
    for k, (j, i) in enumerate(problem.edges):
        if not loss[k] > 0:
            continue
        block = Q[i * n : (i + 1) * n, i * n : (i + 1) * n]
        difference = np.zeros((n, moment.size))
        difference[:, i * n : (i + 1) * n] = moment.couplings[k]
        difference[:, j * n : (j + 1) * n] = -moment.couplings[k]
        lower = np.linalg.cholesky((block + block.T) / 2)
        rows.append(np.sqrt(loss[k] * (1 - loss[k])) * lower.T @ right_inverse(difference))
    rate = float(np.linalg.norm(np.vstack(rows), 2))
    return rate * (1.0 + 100.0 * moment.size * np.finfo(float).eps * float(np.linalg.cond(R)))


def lossy_mse_bound(problem: Problem, gains: Gains, Q: Matrix, S: Matrix | None = None) -> float | None:
    """tr(V Q)/δ with δ = λ_min(Q − T*(Q)) less its rounding: a bound on Σ_i E‖e_i‖² in steady state at
    options.link_loss (X − T*(X) = I gives tr Σ = tr(V X), and Q/δ ⪰ X as T* is positive); None without noise
    or when δ ≤ 0."""
    if problem.noise is None:
        return None
    Q = (Q + Q.T) / 2
    image, rounding = mean_square_decrease(problem, gains, Q, S)
    decrease = float(np.linalg.eigvalsh(Q - image)[0]) - rounding
    if not decrease > 0:
        return None
    return float(np.trace(noise_input(problem, gains, problem.noise) @ Q)) / decrease


def loss_figures(
    problem: Problem,
    gains: Gains,
    S: Matrix | None = None,
    radius: float | None = None,
    mean_square: float | None = None,
) -> dict:
    """Performance's loss fields: loss_margin, loss_floor, mean_square_spectral_radius, lossy_steady_state_mse
    and loss_note. ``radius`` and ``mean_square``: ρ(S) and ρ(T_p) at options.link_loss, if already computed.

    mean_square_spectral_radius and lossy_steady_state_mse only when options.link_loss is given (the latter
    with noise), at every size. Above MAX_LOSS_STATES the margin is null (loss_floor never is).
    """
    figures: dict = {"loss_floor": loss_floor(problem)}
    notes = []
    size = problem.stacked_states
    loss = problem.link_loss
    if size > MAX_LOSS_STATES:
        reason = f"N·n_x = {size} exceeds {MAX_LOSS_STATES}, the limit of the loss margin of every design"
        notes.append(f"{reason}; loss_margin is null (dse_engine.checks.loss.loss_margin computes it)")
    else:
        margin = loss_margin(problem, gains, S, radius=radius)
        figures["loss_margin"] = margin.value
        if margin.note:
            notes.append(margin.note)
    if loss is not None:  # one ρ(T_p) and one stationary solve, matrix-free: at every size, unlike the margin
        if mean_square is None:
            mean_square = mean_square_radius(problem, gains, S)
        figures["mean_square_spectral_radius"] = mean_square
        if figures["mean_square_spectral_radius"] is None:
            notes.append(
                "the spectral radius of the second-moment map did not converge; mean_square_spectral_radius is null"
            )
        mse, note = lossy_mse(problem, gains, loss, S, figures["mean_square_spectral_radius"])
        if mse is not None:
            figures["lossy_steady_state_mse"] = dict(zip(problem.node_ids, map(float, mse), strict=True))
        elif problem.noise is not None:
            notes.append(note)
    figures["loss_note"] = "; ".join(notes) or None
    return figures
