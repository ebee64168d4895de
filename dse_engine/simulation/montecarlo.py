"""Streaming Monte Carlo statistics of per-node estimation errors.

Runs advance side by side (a leading ``runs`` axis on every array) and hand over
the squared error norms ‖e_i(t)‖² of one chunk of steps at a time; only per-step
summaries over the runs are kept, so memory is O(T·N) for the answer itself and
O(chunk·runs·N) for the work, never O(T·runs).

An estimator whose error passes ``threshold`` (or overflows) has diverged: the
statistics stop at the step before, and the step is recorded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dse_engine.model.matrices import Matrix
from dse_engine.simulation.draws import Draws

PERCENTILES = (5.0, 95.0)
# An error this many times the scale of the problem (initial error, noise) means divergence.
DIVERGENCE_FACTOR = 1e6


@dataclass
class Statistics:
    """Per-step summaries over the runs, for t = 0..steps; NaN from ``diverged_at`` on."""

    rmse: Matrix  # (T+1, N) sqrt(mean over runs of ‖e_i(t)‖²)
    low: Matrix  # (T+1, N) 5th percentile over runs of ‖e_i(t)‖
    high: Matrix  # (T+1, N) 95th percentile
    first_run: Matrix  # (T+1, N) ‖e_i(t)‖ of run 0
    steady_state_mse: Matrix | None  # (N,) mean of ‖e_i(t)‖² over runs and t ≥ window_start
    steady_state_stderr: Matrix | None  # (N,) its standard error from the spread of the per-run means
    window_start: int
    diverged_at: int | None = None


class Accumulator:
    def __init__(self, steps: int, runs: int, nodes: int, threshold: float):
        self.steps, self.runs, self.threshold = steps, runs, threshold
        self.window_start = (steps + 1) // 2  # "the last half of the horizon": t = ⌈T/2⌉..T
        shape = (steps + 1, nodes)
        self.rmse, self.low, self.high, self.first_run = (np.full(shape, np.nan) for _ in range(4))
        self._window_sums = np.zeros((runs, nodes))
        self.diverged_at: int | None = None

    def add(self, first_step: int, squared: Matrix) -> bool:
        """Take ‖e_i(t)‖² of shape (c, runs, N) for t = first_step..; False once diverged."""
        with np.errstate(invalid="ignore", over="ignore"):
            norms = np.sqrt(squared)
            bad = ~np.isfinite(norms) | (norms > self.threshold)
        rows = np.flatnonzero(bad.any(axis=(1, 2)))
        if rows.size:
            self.diverged_at = first_step + int(rows[0])
            squared, norms = squared[: rows[0]], norms[: rows[0]]
        steps = slice(first_step, first_step + squared.shape[0])
        self.rmse[steps] = np.sqrt(squared.mean(axis=1))
        if squared.shape[0]:
            self.low[steps], self.high[steps] = np.percentile(norms, PERCENTILES, axis=1)
        self.first_run[steps] = norms[:, 0]
        skip = max(self.window_start - first_step, 0)
        self._window_sums += squared[skip:].sum(axis=0)
        return self.diverged_at is None

    def finish(self) -> Statistics:
        mse = stderr = None
        if self.diverged_at is None:
            per_run = self._window_sums / (self.steps + 1 - self.window_start)
            mse = per_run.mean(axis=0)
            stderr = per_run.std(axis=0, ddof=1) / np.sqrt(self.runs) if self.runs > 1 else None
        return Statistics(
            self.rmse, self.low, self.high, self.first_run, mse, stderr, self.window_start, self.diverged_at
        )


# advance(errors, length, w, v, lost) -> (errors after `length` steps, ‖e_i‖² of shape (length, runs, N))
Advance = Callable[[np.ndarray, int, Matrix | None, Matrix | None, np.ndarray | None], tuple[np.ndarray, Matrix]]


def monte_carlo(
    advance: Advance, initial: np.ndarray, initial_squared: Matrix, draws: Draws, threshold: float
) -> Statistics:
    """Run ``advance`` over every chunk of ``draws`` from ``initial`` (‖e_i(0)‖² given, (runs, N))."""
    accumulator = Accumulator(draws.steps, draws.runs, initial_squared.shape[1], threshold)
    state = initial
    if accumulator.add(0, initial_squared[None]):
        with np.errstate(over="ignore", invalid="ignore"):
            for start, length, w, v, lost in draws.chunks():
                state, squared = advance(state, length, w, v, lost)
                if not accumulator.add(start + 1, squared):
                    break
    return accumulator.finish()


def divergence_threshold(initial_squared: Matrix, noise_scale: float, stationary_mse: float | None = None) -> float:
    """DIVERGENCE_FACTOR times the problem's scale: the largest of 1, the RMS initial error, the noise's
    standard deviation and, when known, the estimator's own stationary RMS error."""
    scale = max(1.0, float(np.sqrt(np.mean(initial_squared))), noise_scale)
    if stationary_mse is not None and np.isfinite(stationary_mse):
        scale = max(scale, float(np.sqrt(stationary_mse)))
    return DIVERGENCE_FACTOR * scale
