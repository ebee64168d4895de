"""Run 0 of a stochastic simulation written out: the noisy plant and eq. (observer) with lost messages.

The trajectories use run 0's own draws of :func:`dse_engine.simulation.stochastic.simulate_stochastic`
(the same request gives the same w(t), v(t) and lost messages), and, as in
:func:`dse_engine.simulation.deterministic.simulate`, x − x̂_i taken from them is checked against
the exact error recursion and cut where the two part ways: on the paper's plant
x grows like 10^t and the difference of two simulated states soon holds no digit.
Memory is O(T): these are asked for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.gains import Gains, GainsLike, as_gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.simulation.deterministic import _input_sequence, _trustworthy_steps
from dse_engine.simulation.stochastic import StochasticLimits, StochasticOptions, design_system, initial_states, prepare


@dataclass(frozen=True)
class NoisyTrajectories:
    node_ids: tuple[str, ...]
    x: Matrix  # (valid + 1, n)
    x_hat: Matrix  # (valid + 1, N, n)
    steps: int  # valid: the last step at which the trajectories are trustworthy
    precision_note: str | None

    def to_dict(self) -> dict[str, Any]:
        """The ``trajectories`` object of a simulation answer."""
        return {
            "steps": self.steps,
            "x": self.x.tolist(),
            "x_hat": {node_id: self.x_hat[:, i, :].tolist() for i, node_id in enumerate(self.node_ids)},
        }


def run_zero_draws(problem: Problem, setup) -> tuple[Matrix, Matrix, np.ndarray]:
    """w (T, n), v (T, p) and lost (T, E) of run 0."""
    T, n, E = setup.steps, problem.n_states, len(problem.edges)
    p = sum(c.shape[0] for c in problem.C)
    w, v, lost = np.zeros((T, n)), np.zeros((T, p)), np.zeros((T, E), dtype=bool)
    for start, length, ws, vs, losts in setup.draws(problem.stacked_states + n + E).chunks():
        rows = slice(start, start + length)
        if ws is not None:
            w[rows] = ws[:, 0]
        if vs is not None:
            v[rows] = vs[:, 0]
        if losts is not None:
            lost[rows] = losts[:, 0]
    return w, v, lost


def stochastic_trajectories(
    problem: Problem,
    gains: GainsLike,
    steps: int,
    options: StochasticOptions | None = None,
    *,
    x0: ArrayLike | None = None,
    xhat0: ArrayLike | None = None,
    inputs: ArrayLike | None = None,
    limits: StochasticLimits | None = None,
) -> NoisyTrajectories:
    """x(t) and x̂_i(t) of run 0, t = 0..valid, for the same request as ``simulate_stochastic``.

    Raises
    ------
    ProblemError
        As :func:`dse_engine.simulation.stochastic.prepare`, and for ``x0``, ``xhat0`` and ``input``.
    """
    gains = as_gains(problem, gains)
    options = options or StochasticOptions()
    limits = limits or StochasticLimits()
    runs = options.runs if 1 <= options.runs <= limits.max_runs else 1  # run 0's start depends on the runs
    xs0, x_hats0, errors = initial_states(problem, runs, max(options.seed, 0), x0, xhat0)
    u = _input_sequence(problem, inputs, steps if 0 <= steps <= limits.max_steps else 0, errors)
    setup = prepare(problem, options, steps, limits=limits, errors=errors)
    if setup.late:
        message = "trajectories are written without late messages; ask for the statistics alone with link_delay"
        raise ProblemError([FieldError("link_delay", message)])
    w, v, lost = run_zero_draws(problem, setup)
    A, B, C, N, n = problem.A, problem.B, problem.C, problem.n_nodes, problem.n_states
    offsets = np.cumsum([0, *(c.shape[0] for c in C)])
    x = np.empty((steps + 1, n))
    x_hat = np.empty((steps + 1, N, n))
    x[0], x_hat[0] = xs0[0], x_hats0[0]
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(steps):
            estimates = x_hat[t]
            y = [C[i] @ x[t] + v[t, offsets[i] : offsets[i + 1]] for i in range(N)]
            for i in range(N):
                mixed = gains.W[i, i] * estimates[i]
                correction = gains.L[i] @ (C[i] @ estimates[i] - y[i])
                for k, (j, target) in enumerate(problem.edges):
                    if target == i:
                        neighbour = estimates[i] if lost[t, k] else estimates[j]  # a lost message: own estimate
                        mixed = mixed + gains.W[i, j] * neighbour
                        correction = correction + gains.M[k] @ (neighbour - estimates[i])
                x_hat[t + 1, i] = A @ mixed + B @ u[t] + correction
            x[t + 1] = A @ x[t] + B @ u[t] + w[t]
    exact = _exact_errors(problem, gains, x[0] - x_hat[0], w, v, lost)
    norms = np.linalg.norm(exact, axis=2)
    valid, note = _trustworthy_steps(x, x_hat, exact, norms)
    return NoisyTrajectories(problem.node_ids, x[: valid + 1], x_hat[: valid + 1], valid, note)


def _exact_errors(problem: Problem, gains: Gains, e0: Matrix, w: Matrix, v: Matrix, lost: np.ndarray) -> Matrix:
    """The error recursion of run 0, step by step, shaped (T+1, N, n)."""
    system = design_system(problem, gains)
    T = w.shape[0]
    errors = np.empty((T + 1, e0.size))
    errors[0] = e0.reshape(-1)
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(T):
            e, _ = system.advance(errors[t][None], 1, w[t][None, None], v[t][None, None], lost[t][None, None])
            errors[t + 1] = e[0]
    return errors.reshape(T + 1, problem.n_nodes, problem.n_states)
