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
upper bound, the first unstable one closes the bracket, and Brent's method (scipy's
``brentq``) narrows it; the stable end is reported. A note says when ρ fell again
between the points evaluated. The margin costs about ten evaluations of ρ(T_p)
(ARPACK on the second-moment map), so a design computes it only when asked for:
with options.link_loss, or options.loss_margin = true (:func:`loss_figures`); the
search itself is :meth:`dse_engine.checks.evaluation.Evaluation.loss_margin`.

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

Bursty loss (Gilbert–Elliott chains, :mod:`dse_engine.model.loss_model`): the same argument with the
moment conditioned on "all of node i's in-edges bad now" (a Markov jump system, :mod:`dse_engine.checks.markov_loss`):
they stay bad together in the next step with probability q_i = Π_k (1 − b_k), and then z⁺ = λz plus noise, so
mean-square stability needs q_i |λ|² < 1 (for independent loss 1 − b_k = p_k, the bound above). Bursts make it
stricter at the same mean loss: on G_b, 1 − b < 10⁻² is needed at node 1, whatever a.

At options.link_loss (one probability per edge, :attr:`Problem.link_loss`) a design's
claims are re-checked here from its gains and Q, never taken from the solver: the
exact ρ(T_p) (:attr:`Evaluation.mean_square_radius`, which decides the outcome through
:func:`mean_square_refusal`), the mean-square rate Q certifies
(:func:`certified_mean_square_rate`) and the lossy MSE bound it proves
(:func:`lossy_mse_bound`); see docs/lossy_design.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dse_engine.checks.detectability import undetectable_modes
from dse_engine.checks.evaluation import (
    MARGIN_TOLERANCE,
    MAX_LOSS_STATES,
    NOT_MEAN_SQUARE_STABLE,
    Evaluation,
    Margin,
    evaluate,
    in_degrees,
)
from dse_engine.checks.second_moment import noise_input
from dse_engine.checks.verification import ROUNDING_SAFETY
from dse_engine.model.gains import GainsLike
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem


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


@dataclass(frozen=True)
class FloorCrossing:
    """Why no gains can be mean-square stable at options.link_loss: node ``node`` loses all its ``degree``
    in-messages with probability ``all_lost`` and then runs open loop on the mode ``mode`` it cannot see alone,
    so E|z(t+1)|² ≥ all_lost·|mode|²·E|z(t)|² with all_lost·|mode|² ≥ 1 (the module docstring)."""

    node: str
    mode: complex
    degree: int
    # the probability that all the node's in-messages, lost now, are lost in the next step too: the product of
    # its in-edges' loss probabilities (independent loss) or of their 1 − p_recover (Gilbert–Elliott)
    all_lost: float

    @property
    def growth(self) -> float:
        return self.all_lost * abs(self.mode) ** 2


def floor_crossing(problem: Problem) -> FloorCrossing | None:
    """The node and mode at which options.link_loss is at or above the loss floor (per edge: the probability that
    all of a node's in-messages are lost, times |λ|², is ≥ 1), the largest such growth; None when there is none
    (or no message is lost). At a uniform loss p it is not None exactly when p ≥ :func:`loss_floor`."""
    chains = problem.link_chains
    if chains is None:
        return None
    stays = chains.stays_lost()
    worst: FloorCrossing | None = None
    tolerance = problem.options.detectability_tolerance
    for i, C in enumerate(problem.C):
        incoming = [k for k, (_, target) in enumerate(problem.edges) if target == i]
        all_lost = float(np.prod(stays[incoming])) if incoming else 0.0
        if not all_lost > 0:
            continue
        for mode in undetectable_modes(problem.A, C, tolerance):
            crossing = FloorCrossing(problem.node_ids[i], mode, len(incoming), all_lost)
            if crossing.growth >= 1 and (worst is None or crossing.growth > worst.growth):
                worst = crossing
    return worst


def loss_margin(problem: Problem, gains: GainsLike | Evaluation, tolerance: float = MARGIN_TOLERANCE) -> Margin:
    """The largest uniform loss probability p with mean-square stable errors on all of [0, p], to ``tolerance``.

    ``gains`` may be their :class:`Evaluation`, whose ρ(S) it reuses. None (with a note) when the errors are not
    stable without loss or ρ(T) could not be computed.
    """
    return evaluate(problem, gains).loss_margin(tolerance)


def mean_square_refusal(problem: Problem, gains: GainsLike | Evaluation) -> str | None:
    """Why these gains are not mean-square stable at options.link_loss (by the exact test); None when they are
    or when the problem loses no message. ``gains`` may be their Evaluation, which keeps ρ(T_p)."""
    if not problem.loses_messages:
        return None
    radius, reason = evaluate(problem, gains).loss_radius()
    if radius is None:
        return f"{reason}, so mean-square stability under options.link_loss is unproven"
    if not radius < 1:
        name = "ρ of the Markov second-moment map" if problem.bursty_loss else "ρ(T_p)"
        return f"they are not mean-square stable at options.link_loss: {name} = {radius:.6g} ≥ 1"
    return None


def mean_square_decrease(problem: Problem, gains: GainsLike | Evaluation, Q: Matrix) -> tuple[Matrix, float]:
    """T*(Q) = S̄ᵀQS̄ + Σ_k p_k(1 − p_k) G_kᵀQG_k at options.link_loss and a bound on its rounding error."""
    moment = evaluate(problem, gains).moment
    loss = problem.link_loss
    Q = (Q + Q.T) / 2
    image = moment.adjoint(Q, loss)
    weights = loss * (1 - loss)
    spread = 4 * sum(w * np.linalg.norm(K, 2) ** 2 for w, K in zip(weights, moment.couplings, strict=True))
    scale = np.linalg.norm(Q, 2) * (1 + np.linalg.norm(moment.mean(loss), 2) ** 2 + spread)
    return image, ROUNDING_SAFETY * moment.size * np.finfo(float).eps * scale


def certified_mean_square_rate(problem: Problem, gains: GainsLike | Evaluation, Q: Matrix) -> float | None:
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
    moment = evaluate(problem, gains).moment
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


def lossy_mse_bound(problem: Problem, gains: GainsLike | Evaluation, Q: Matrix) -> float | None:
    """tr(V Q)/δ with δ = λ_min(Q − T*(Q)) less its rounding: a bound on Σ_i E‖e_i‖² in steady state at
    options.link_loss (X − T*(X) = I gives tr Σ = tr(V X), and Q/δ ⪰ X as T* is positive); None without noise
    or when δ ≤ 0."""
    if problem.noise is None:
        return None
    evaluation = evaluate(problem, gains)
    Q = (Q + Q.T) / 2
    image, rounding = mean_square_decrease(problem, evaluation, Q)
    decrease = float(np.linalg.eigvalsh(Q - image)[0]) - rounding
    if not decrease > 0:
        return None
    return float(np.trace(noise_input(problem, evaluation.gains, problem.noise) @ Q)) / decrease


def loss_figures(problem: Problem, gains: GainsLike | Evaluation) -> dict:
    """Performance's loss fields: loss_margin, loss_floor, mean_square_spectral_radius, lossy_steady_state_mse
    and loss_note, read from the gains' Evaluation.

    The loss margin only when asked for: with options.link_loss (a design for lost messages) or
    options.loss_margin, up to N·n_x = MAX_LOSS_STATES; otherwise it is null and loss_note says how to ask.
    mean_square_spectral_radius and lossy_steady_state_mse only when options.link_loss is given (the latter
    with noise), at every size. loss_floor always.
    """
    evaluation = evaluate(problem, gains)
    figures: dict = {"loss_floor": loss_floor(problem)}
    notes = []
    size = problem.stacked_states
    loss = problem.link_loss
    if loss is None and not problem.options.loss_margin:
        notes.append(
            "loss_margin is not computed unless asked for: set options.loss_margin = true (or options.link_loss),"
            " or call dse_engine.checks.loss.loss_margin"
        )
    elif size > MAX_LOSS_STATES:
        reason = f"N·n_x = {size} exceeds {MAX_LOSS_STATES}, the limit of the loss margin of every design"
        notes.append(f"{reason}; loss_margin is null (dse_engine.checks.loss.loss_margin computes it)")
    else:
        margin = evaluation.loss_margin()
        figures["loss_margin"] = margin.value
        if margin.note:
            notes.append(margin.note)
    if loss is not None:  # one ρ(T_p) and one stationary solve: at every size, unlike the margin
        figures["mean_square_spectral_radius"] = evaluation.mean_square_radius
        if figures["mean_square_spectral_radius"] is None and not problem.bursty_loss:
            notes.append(
                "the spectral radius of the second-moment map did not converge; mean_square_spectral_radius is null"
            )
        figures["loss_model"] = "gilbert_elliott" if problem.bursty_loss else "independent"
        if problem.bursty_loss:
            markov = evaluation.markov()
            exact = "" if markov.refusal else f", exact (a Markov jump system of {markov.modes} loss modes)"
            notes.append(
                "mean_square_spectral_radius and lossy_steady_state_mse are for the Gilbert–Elliott model of"
                f" options.link_loss{exact}; loss_margin and loss_floor are for independent loss"
            )
            if figures["mean_square_spectral_radius"] is None:
                notes.append(f"{markov.radius().reason}; mean_square_spectral_radius is null")
        if problem.noise is not None:
            mse, reason = evaluation.lossy_mse()
            if mse is not None:
                figures["lossy_steady_state_mse"] = dict(zip(problem.node_ids, map(float, mse), strict=True))
            else:
                at = "not mean-square stable at options.link_loss" if reason == NOT_MEAN_SQUARE_STABLE else reason
                notes.append(f"{at}; lossy_steady_state_mse is null")
    figures["loss_note"] = "; ".join(notes) or None
    return figures
