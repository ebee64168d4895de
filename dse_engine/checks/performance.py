"""Certificate and performance figures of a design, computed from the gains and Q alone.

Noise: e(t+1) = S e(t) + F ξ(t) with F ξ = (1⊗I) w + blkdiag(L_i) v, so the
noise enters with covariance V = (1⊗I) Σ_w (1⊗I)ᵀ + blkdiag(L_i Σ_i L_iᵀ) and
the steady-state error covariance Σ_e solves Σ_e = S Σ_e Sᵀ + V.

MSE bound: if Q − SᵀQS ⪰ δI with δ > 0, then X = Σ_t (Sᵗ)ᵀSᵗ (the solution of
X − SᵀXS = I) satisfies X ⪯ Q/δ, because Q/δ − X = Σ_t (Sᵗ)ᵀ(Q/δ − SᵀQS/δ − I)Sᵗ ⪰ 0.
Hence tr Σ_e = Σ_t tr(Sᵗ V (Sᵗ)ᵀ) = tr(V X) ≤ tr(V Q)/δ: the bound the
min-variance SDP minimises (there δ = 1), re-checked here for any Q.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from dse_engine.checks.detectability import unobservable_modes
from dse_engine.checks.evaluation import Evaluation, evaluate
from dse_engine.checks.evaluation import noise_covariance as noise_covariance  # where the figures' callers look
from dse_engine.checks.evaluation import steady_state_covariance as steady_state_covariance
from dse_engine.checks.information_floor import InformationFloorError, information_floor_mse
from dse_engine.checks.kalman import KalmanError, steady_state_predictor
from dse_engine.checks.loss import certified_mean_square_rate, loss_figures, lossy_mse_bound
from dse_engine.checks.quality import Certificate, Performance
from dse_engine.checks.verification import certified_rate, lyapunov_decrease
from dse_engine.model.gains import GainsLike
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem

LARGE = 300  # N·n_x from which transient() uses sparse products and Lanczos norms
SETTLING_LEVEL = 0.01  # settling_steps: first t with ‖Sᵗ‖₂ ≤ this
HORIZON = 1000  # steps examined for settling_steps and peak_gain


def rate_floor(problem: Problem) -> float:
    """Largest |λ| of A on the jointly unobservable subspace of (col C_i, A); 0 when observable."""
    modes = unobservable_modes(problem.A, problem.stacked_C(), problem.options.detectability_tolerance)
    return float(np.max(np.abs(modes))) if modes.size else 0.0


def transient(S: Matrix, horizon: int = HORIZON) -> tuple[int | None, float]:
    """(settling_steps, peak_gain) of Sᵗ over t ≤ horizon.

    ‖·‖_F/√n ≤ ‖·‖₂ ≤ ‖·‖_F screens the steps: the exact 2-norm is computed only
    where it could set a new peak or reach the settling level. Once ‖Sᵗ‖₂ ≤ 0.01,
    ‖S^{t+k}‖₂ ≤ 0.01·‖S^k‖₂, so no later step exceeds the peak found so far.
    """
    size = S.shape[0]
    # S has the graph's block sparsity: on a large network a sparse product and a Lanczos
    # estimate of the largest singular value (to machine precision) replace dense ones.
    large = size > LARGE
    step = scipy.sparse.csr_array(S) if large else S
    power = np.eye(size)
    peak = 1.0
    direction = None  # the last top right singular vector: Sᵗ's is close to Sᵗ⁻¹'s, so Lanczos starts there
    for t in range(1, horizon + 1):
        power = step @ power
        frobenius = float(np.linalg.norm(power))
        if frobenius <= peak and frobenius > SETTLING_LEVEL * np.sqrt(size):
            continue
        if large:
            norm, direction = _two_norm(power, direction)
        else:
            norm = float(np.linalg.norm(power, 2))
        peak = max(peak, norm)
        if norm <= SETTLING_LEVEL:
            return t, peak
        if not np.isfinite(norm):
            break
    return None, peak


def _two_norm(matrix: Matrix, start: Matrix | None = None) -> tuple[float, Matrix | None]:
    """‖matrix‖₂ by Lanczos (ARPACK to machine precision) from ``start``, and the top right singular vector.

    Started cold on a design's Sᵗ, ARPACK can need thousands of iterations (clustered singular values);
    from the previous power's vector it needs few. Falls back to the SVD, without a vector.
    """
    try:
        _, sigma, right = scipy.sparse.linalg.svds(matrix, k=1, v0=start, return_singular_vectors="vh")
        return float(sigma[0]), right[0]
    except (scipy.sparse.linalg.ArpackError, ValueError):  # ArpackNoConvergence among them
        return float(np.linalg.norm(matrix, 2)), None


def mse_bound(problem: Problem, gains: GainsLike | Evaluation, Q: Matrix) -> float | None:
    """tr(V Q)/δ with δ = λ_min(Q − SᵀQS) less its rounding bound; None if δ ≤ 0 (no bound) or no noise.

    ``gains`` may be their :class:`~dse_engine.checks.evaluation.Evaluation`, whose S it reuses.
    """
    if problem.noise is None:
        return None
    evaluation = evaluate(problem, gains)
    Q = (Q + Q.T) / 2
    decrease, rounding = lyapunov_decrease(evaluation.S, Q)
    if not decrease - rounding > 0 or np.linalg.eigvalsh(Q)[0] <= 0:
        return None
    return float(np.trace(noise_covariance(problem, evaluation.gains) @ Q)) / (decrease - rounding)


def certificate(
    problem: Problem, gains: GainsLike | Evaluation, Q: Matrix, lyapunov: str
) -> tuple[Certificate, list[str]]:
    """The bounds ``Q`` proves for these gains, each recomputed; notes say which bound ``Q`` does not give.

    A note is no failure: the gains are verified from S alone, and a note only says that the design's own
    ``Q`` proves less than they do (a Q of the start is often not a Lyapunov matrix of the final S).
    ``gains`` may be their Evaluation (their verification's), whose figures it reuses.
    """
    evaluation = evaluate(problem, gains)
    notes = []
    rate = certified_rate(evaluation.S, Q)
    if rate is None or not rate < 1:
        detail = "is not positive definite" if rate is None else f"gives λ = {rate:.6g}"
        notes.append(f"the design's own Q does not bound the decay rate below 1 (it {detail}), so rate_bound is null")
        rate = None
    bound = mse_bound(problem, evaluation, Q)
    if problem.noise is not None and bound is None:
        notes.append(
            "the design's own Q does not bound the MSE (Q − SᵀQS is not positive definite in floating point),"
            " so mse_bound is null; steady_state_mse is the exact MSE"
        )
    lossy: dict = {}
    if problem.bursty_loss:
        notes.append(
            "the design's Q bounds independent loss only, not the bursty options.link_loss, so mean_square_rate and"
            " lossy_mse_bound are null; the exact Markov test proves mean-square stability"
            " (performance.mean_square_spectral_radius)"
        )
    elif problem.link_loss is not None:
        lossy = _lossy_certificate(problem, evaluation, Q, notes)
    return Certificate(lyapunov=lyapunov, rate_bound=rate, mse_bound=bound, **lossy), notes


def _lossy_certificate(problem: Problem, evaluation: Evaluation, Q: Matrix, notes: list[str]) -> dict:
    """mean_square_rate and lossy_mse_bound that Q proves at options.link_loss, recomputed; notes when it does not."""
    rate = certified_mean_square_rate(problem, evaluation, Q)
    if rate is None or not rate < 1:
        detail = "is not positive definite" if rate is None else f"gives λ = {rate:.6g}"
        notes.append(
            f"the design's own Q does not bound the mean-square decay rate at options.link_loss below 1 (it {detail}),"
            " so mean_square_rate is null; performance.mean_square_spectral_radius is the exact test"
        )
        rate = None
    bound = lossy_mse_bound(problem, evaluation, Q)
    if problem.noise is not None and bound is None:
        notes.append("the design's own Q does not bound the lossy steady-state MSE, so lossy_mse_bound is null")
    return {"mean_square_rate": rate, "lossy_mse_bound": bound}


def centralized_kalman_mse(problem: Problem) -> dict[str, float] | None:
    """Per node, tr P of the centralised steady-state predictor with every sensor; None if it does not exist."""
    noise = problem.noise
    if noise is None:
        return None
    try:
        predictor = steady_state_predictor(problem.A, problem.stacked_C(), noise.process, noise.stacked_measurement())
    except KalmanError:
        return None
    return dict.fromkeys(problem.node_ids, predictor.mse)


def performance(problem: Problem, gains: GainsLike | Evaluation) -> Performance:
    """The figures of ``gains``, read from their Evaluation (pass it to reuse what their verification and the
    exact test the outcome rests on computed). The loss margin only when asked for (:func:`loss_figures`)."""
    evaluation = evaluate(problem, gains)
    settling, peak = transient(evaluation.S)
    return Performance(
        spectral_radius=evaluation.spectral_radius,
        settling_steps=settling,
        peak_gain=peak,
        rate_floor=rate_floor(problem),
        steady_state_mse=evaluation.steady_state_mse,
        centralized_kalman_mse=centralized_kalman_mse(problem),
        information_floor_mse=_information_floor(problem),
        **loss_figures(problem, evaluation),
    )


def _information_floor(problem: Problem) -> dict[str, float] | None:
    """The information floor per node; None where :func:`information_floor_mse` gives a reason instead."""
    if problem.noise is None:
        return None
    try:
        return information_floor_mse(problem)
    except InformationFloorError:
        return None
