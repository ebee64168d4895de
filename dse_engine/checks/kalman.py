"""The steady-state Kalman one-step predictor with every measurement at one place.

    x̂(t+1) = A x̂(t) + B u(t) + K (y(t) − C x̂(t)),   K = A P Cᵀ (C P Cᵀ + R)⁻¹

where P, the steady-state covariance of the prediction error x − x̂, solves the
filtering Riccati equation P = A P Aᵀ + Σ_w − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ. With
C = col(C_i) and R = blkdiag(Σ_i) it is the floor that no distributed estimator
of the same measurements beats in mean-square error.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_are, solve_discrete_lyapunov

from dse_engine.checks.verification import spectral_radius
from dse_engine.model.matrices import Matrix


class KalmanError(ValueError):
    """The Riccati equation has no stabilising solution for these matrices."""


@dataclass(frozen=True, eq=False)
class KalmanPredictor:
    gain: Matrix  # K, n×p
    error_covariance: Matrix  # P, n×n

    @property
    def mse(self) -> float:
        """E‖x − x̂‖² in steady state: tr P."""
        return float(np.trace(self.error_covariance))


def steady_state_predictor(A: Matrix, C: Matrix, process: Matrix, measurement: Matrix) -> KalmanPredictor:
    """The stabilising solution for (A, C, Σ_w, R); raises :class:`KalmanError` when there is none.

    R must be positive definite: a noise-free measurement makes the Riccati
    equation singular.
    """
    n = A.shape[0]
    if C.shape[0] == 0:
        if spectral_radius(A) >= 1:
            raise KalmanError("no measurements and A is not stable: the prediction error grows without bound")
        P = solve_discrete_lyapunov(A, process)
        return KalmanPredictor(gain=np.zeros((n, 0)), error_covariance=(P + P.T) / 2)
    if np.linalg.eigvalsh((measurement + measurement.T) / 2)[0] <= 0:
        raise KalmanError("the measurement noise covariance R is singular; the Kalman filter needs R ≻ 0")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", LinAlgWarning)
            P = solve_discrete_are(A.T, C.T, process, measurement)
    except (np.linalg.LinAlgError, ValueError) as error:
        raise KalmanError(f"the Riccati equation has no stabilising solution ({error})") from None
    P = (P + P.T) / 2
    K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + measurement)
    if not np.all(np.isfinite(P)) or spectral_radius(A - K @ C) >= 1:
        raise KalmanError("the Riccati solution does not stabilise A − KC: (C, A) is not detectable")
    return KalmanPredictor(gain=K, error_covariance=P)
