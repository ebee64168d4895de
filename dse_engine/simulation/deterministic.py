"""Simulation of the plant and the N observers of eq. (observer).

The estimation errors are computed through the error dynamics e(t+1) = S e(t)
(eq. (error_dynamics)), which involve only the errors and stay accurate however
large x grows. The paper's plant has an eigenvalue of 10: x(t) grows like 10^t,
and x(t) − x̂_i(t) taken from two separately simulated trajectories loses every
digit within tens of steps. When trajectories are asked for, they come from a
full plant-and-observer run, which is compared with the exact errors; the step
where the two part ways is reported and the trajectories are cut there instead
of returning noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, Field

from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.gains import Gains, GainsLike, as_gains, error_matrix
from dse_engine.model.matrices import Matrix, MatrixRows, as_matrix, as_vector
from dse_engine.model.problem import Problem

# A trajectory difference is trusted while it matches the exact error to this
# fraction of the error's own size.
AGREEMENT_TOLERANCE = 1e-6
# The default limit on T of every simulation: the command line's, StochasticLimits.max_steps and the
# service's DSE_MAX_SIMULATION_STEPS (which may set another).
MAX_STEPS = 10_000


class Trajectories(BaseModel):
    steps: int = Field(description="The last step at which the trajectories are trustworthy.")
    x: MatrixRows = Field(description="x(t), one row per step.")
    x_hat: dict[str, MatrixRows] = Field(description="x̂_i(t) per node, one row per step.")


class SimulationDocument(BaseModel):
    """A simulation as JSON: what ``dse simulate`` prints and ``POST /designs/{id}/simulations`` returns."""

    steps: int
    error_norms: dict[str, list[float]] = Field(description="‖x(t) − x̂_i(t)‖ per node, t = 0..T.")
    trajectories: Trajectories | None = None
    precision_note: str | None = None


@dataclass(frozen=True)
class SimulationResult:
    steps: int
    node_ids: tuple[str, ...]
    error_norms: Matrix  # (steps + 1, N): ‖x(t) − x̂_i(t)‖ from the error dynamics
    x: Matrix | None = None  # (valid + 1, n) plant states, when trajectories were asked for
    x_hat: Matrix | None = None  # (valid + 1, N, n) estimates
    trajectory_steps: int | None = None  # last step at which the trajectories are trustworthy
    precision_note: str | None = None
    sample_period: float | None = None  # h of a continuous-time plant: step t is at t·h seconds

    def to_document(self) -> SimulationDocument:
        trajectories = None
        if self.x is not None:
            trajectories = Trajectories(
                steps=self.trajectory_steps,
                x=self.x.tolist(),
                x_hat={node_id: self.x_hat[:, i, :].tolist() for i, node_id in enumerate(self.node_ids)},
            )
        return SimulationDocument(
            steps=self.steps,
            error_norms={node_id: self.error_norms[:, i].tolist() for i, node_id in enumerate(self.node_ids)},
            trajectories=trajectories,
            precision_note=self.precision_note,
        )

    def to_dict(self) -> dict[str, Any]:
        return self.to_document().model_dump(mode="json")


def _initial_states(
    problem: Problem, x0: ArrayLike | None, xhat0: ArrayLike | None, seed: int | None, errors: list[FieldError]
) -> tuple[np.ndarray, np.ndarray]:
    n, N = problem.n_states, problem.n_nodes
    if seed is not None and seed < 0:  # numpy refuses a negative seed with a bare ValueError
        errors.append(FieldError("seed", f"seed must be ≥ 0, got {seed}"))
        seed = 0
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n) if x0 is None else as_vector(x0, "x0", n, errors)
    if xhat0 is None:
        x_hat = rng.standard_normal((N, n))
    elif _is_flat(xhat0):
        vector = as_vector(xhat0, "xhat0", n, errors)
        x_hat = None if vector is None else np.tile(vector, (N, 1))
    else:
        x_hat = as_matrix(xhat0, "xhat0", errors, rows=N, columns=n, columns_reason=f"n = {n}")
    return x, x_hat


def _is_flat(value: ArrayLike) -> bool:
    """A single vector (not a list of rows)."""
    if isinstance(value, np.ndarray):
        return value.ndim <= 1
    if not isinstance(value, (list, tuple)):
        return True
    return not any(isinstance(item, (list, tuple, np.ndarray)) for item in value)


def _input_sequence(problem: Problem, inputs: ArrayLike | None, steps: int, errors: list[FieldError]) -> Matrix:
    m = problem.n_inputs
    if inputs is None:
        return np.zeros((steps, m))
    if _is_flat(inputs):
        vector = as_vector(inputs, "input", m, errors)
        return np.zeros((steps, m)) if vector is None else np.tile(vector, (steps, 1))
    sequence = as_matrix(inputs, "input", errors, rows=steps, columns=m, columns_reason=f"B has {m} columns")
    return np.zeros((steps, m)) if sequence is None else sequence


def simulate(
    problem: Problem,
    gains: GainsLike,
    steps: int,
    *,
    x0: ArrayLike | None = None,
    xhat0: ArrayLike | None = None,
    inputs: ArrayLike | None = None,
    seed: int | None = None,
    trajectories: bool = False,
    max_steps: int = MAX_STEPS,
) -> SimulationResult:
    """Simulate ``steps`` steps and return the per-node error norms for t = 0..steps.

    Parameters
    ----------
    x0 : (n,) array, optional
        Plant state at t = 0; drawn from N(0, I) with ``seed`` when omitted.
    xhat0 : (n,) or (N, n) array, optional
        Initial estimates (one vector for every node, or one row per node).
    inputs : (m,) or (steps, m) array, optional
        Zero when omitted, constant for a vector, one row per step otherwise.
    trajectories : bool
        Also return x(t) and x̂_i(t) from a full plant-and-observer run.
    max_steps : int
        The largest ``steps`` accepted (the service passes its own limit).
    """
    errors: list[FieldError] = []
    if not 0 <= steps <= max_steps:
        errors.append(FieldError("steps", f"steps must be between 0 and {max_steps}, got {steps}"))
        steps = 0
    x, x_hat = _initial_states(problem, x0, xhat0, seed, errors)
    u = _input_sequence(problem, inputs, steps, errors)
    if errors:
        raise ProblemError(errors)

    gains = as_gains(problem, gains)
    S = error_matrix(problem, gains)
    n, N = problem.n_states, problem.n_nodes
    e = (x[None, :] - x_hat).reshape(-1)
    exact = np.empty((steps + 1, N * n))
    exact[0] = e
    for t in range(steps):
        exact[t + 1] = S @ exact[t]
    norms = np.linalg.norm(exact.reshape(steps + 1, N, n), axis=2)
    if not trajectories:
        return SimulationResult(steps, problem.node_ids, norms, sample_period=problem.sample_period)

    xs, x_hats = _plant_and_observers(problem, gains, x, x_hat, u)
    valid, note = _trustworthy_steps(xs, x_hats, exact.reshape(steps + 1, N, n), norms)
    return SimulationResult(
        steps, problem.node_ids, norms, xs[: valid + 1], x_hats[: valid + 1], valid, note, problem.sample_period
    )


def _plant_and_observers(
    problem: Problem, gains: Gains, x: np.ndarray, x_hat: np.ndarray, u: Matrix
) -> tuple[Matrix, Matrix]:
    """x(t+1) = A x + B u and eq. (observer) at every node, written out literally."""
    A, B = problem.A, problem.B
    steps = u.shape[0]
    xs = np.empty((steps + 1, *x.shape))
    x_hats = np.empty((steps + 1, *x_hat.shape))
    xs[0], x_hats[0] = x, x_hat
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(steps):
            current, estimates = xs[t], x_hats[t]
            following = np.empty_like(estimates)
            for i in range(problem.n_nodes):
                consensus = gains.W[i, i] * estimates[i]
                correction = gains.L[i] @ (problem.C[i] @ estimates[i] - problem.C[i] @ current)
                for k, (j, target) in enumerate(problem.edges):
                    if target == i:
                        consensus = consensus + gains.W[i, j] * estimates[j]
                        correction = correction + gains.M[k] @ (estimates[j] - estimates[i])
                following[i] = A @ consensus + B @ u[t] + correction
            xs[t + 1] = A @ current + B @ u[t]
            x_hats[t + 1] = following
    return xs, x_hats


def _trustworthy_steps(xs: Matrix, x_hats: Matrix, exact: Matrix, norms: Matrix) -> tuple[int, str | None]:
    """Last step at which x − x̂_i from the trajectories agrees with the exact error."""
    steps = xs.shape[0] - 1
    with np.errstate(over="ignore", invalid="ignore"):
        difference = xs[:, None, :] - x_hats
        discrepancy = np.linalg.norm(difference - exact, axis=2)
    bad = ~np.isfinite(discrepancy) | (discrepancy > AGREEMENT_TOLERANCE * norms)
    if not bad.any():
        return steps, None
    first_bad = int(np.argwhere(bad.any(axis=1))[0, 0])
    magnitude = float(np.abs(xs[first_bad]).max()) if np.all(np.isfinite(xs[first_bad])) else float("inf")
    note = (
        f"Trajectories lose precision at step {first_bad}: ‖x‖ reaches {magnitude:.3g}, so x − x̂_i"
        " from the simulated states no longer matches the exact error dynamics; they are returned"
        f" up to step {first_bad - 1} only. The error norms come from e(t+1) = S e(t) and are exact."
    )
    return max(first_bad - 1, 0), note
