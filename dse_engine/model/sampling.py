"""A continuous-time plant sampled with a zero-order hold, and its process noise by Van Loan's method.

The plant ``system.time = "continuous"`` of the problem document is

    ẋ = A_c x + B_c u + w_c,        E[w_c(t) w_c(s)ᵀ] = Q_c δ(t − s)

with u held constant over each sample period h. At the sampling instants t_k = k h it is the
discrete plant x(k+1) = A x(k) + B u(k) + w(k) of the paper's "Problem Statement" with

    A = e^{A_c h},   B = ∫₀ʰ e^{A_c s} ds B_c,   Σ_w = Cov w(k) = ∫₀ʰ e^{A_c s} Q_c e^{A_cᵀ s} ds,

which is what dse designs on. A and B are the blocks of one matrix exponential (Franklin, Powell
and Workman, *Digital Control of Dynamic Systems*, §6.3); Σ_w is Van Loan's formula (C. F. Van
Loan, "Computing integrals involving the matrix exponential", IEEE TAC 23(3), 1978), as MATLAB's
``kalmd`` computes it. The measurement noise is not transformed: its covariance is that of each
sample y_i(t_k) (see :mod:`dse_engine.model.noise`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from dse_engine.model.matrices import Matrix


@dataclass(frozen=True, eq=False)
class Sampling:
    """The continuous-time plant that a :class:`~dse_engine.model.problem.Problem`'s A and B sample.

    Attributes
    ----------
    A : (n, n) array, A_c
    B : (n, m) array, B_c
    period : float, the sample period h > 0
    """

    A: Matrix
    B: Matrix
    period: float


def zero_order_hold(A: Matrix, B: Matrix, period: float) -> tuple[Matrix, Matrix]:
    """A_d = e^{A h} and B_d = ∫₀ʰ e^{A s} ds B, from expm([[A, B], [0, 0]] h) = [[A_d, B_d], [0, I]].

    Parameters
    ----------
    A : (n, n) array
    B : (n, m) array, m may be 0
    period : float, h > 0
    """
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported by the caller, by field
        exponential = expm(block * period)
    return exponential[:n, :n], exponential[:n, n:]


def van_loan(A: Matrix, Q: Matrix, period: float) -> Matrix:
    """Q_d = ∫₀ʰ e^{A s} Q e^{Aᵀ s} ds, the covariance of the sampled process noise.

    With F = expm([[−A, Q], [0, Aᵀ]] h): F₂₂ = e^{Aᵀ h} and F₁₂ = e^{−A h} Q_d, so Q_d = F₂₂ᵀ F₁₂
    (Van Loan 1978, Theorem 1; MATLAB's ``kalmd``).

    Parameters
    ----------
    A : (n, n) array, A_c
    Q : (n, n) array, the intensity Q_c (symmetric positive semidefinite)
    period : float, h > 0

    Returns
    -------
    (n, n) array, symmetric
    """
    n = A.shape[0]
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -A
    block[:n, n:] = Q
    block[n:, n:] = A.T
    exponential = expm(block * period)
    sampled = exponential[n:, n:].T @ exponential[:n, n:]
    return (sampled + sampled.T) / 2
