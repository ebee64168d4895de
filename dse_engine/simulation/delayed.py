"""The delayed error system run for many runs at once (Monte Carlo), and its per-node squared errors.

Edge j → i delivers x̂_j d steps late and node i uses A^d x̂_j(t − d): the errors then follow the delayed error
system z(t+1) = Z z(t) + G (w(t), v(t)) of :mod:`dse_engine.checks.delays` (whose Z is checked there against
eq. (observer) run literally), stepped for all runs at once; only e(t), z's first N blocks, is measured. Before
t = 0 the history is e(−k) = e(0) and w(−k) = 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dse_engine.checks.delays import delayed_error_system
from dse_engine.checks.random_delays import late_changes
from dse_engine.model.gains import Gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem


class DelayedRecursion:
    """``advance`` for :func:`~dse_engine.simulation.montecarlo.monte_carlo` with per-edge delays."""

    def __init__(self, problem: Problem, gains: Gains, delays: Sequence[int], depth: int | None = None):
        system = delayed_error_system(problem, gains, delays, depth)
        n = problem.n_states
        self.nodes, self.n = problem.n_nodes, n
        self.states = system.transition.shape[0]
        self.copies = (self.states - system.error_states) // n  # z's blocks after e(t)
        self.transition_t = system.transition.T.copy()
        self.process_t, self.measurement_t = system.noise_input[:, :n].T.copy(), system.noise_input[:, n:].T.copy()

    def start(self, e0: Matrix) -> Matrix:
        """z(0) of runs starting at e(0) (runs, N·n): e(−k) = e(0), no noise before t = 0."""
        runs, depth = e0.shape[0], self.copies // (self.nodes + 1)
        return np.hstack([np.tile(e0, (1, depth + 1)), np.zeros((runs, depth * self.n))])

    def advance(
        self, z: Matrix, length: int, w: Matrix | None, v: Matrix | None, lost: np.ndarray | None
    ) -> tuple[Matrix, Matrix]:
        if lost is not None:
            raise ValueError("late messages are simulated without lost messages")
        runs = z.shape[0]
        squared = np.empty((length, runs, self.nodes))
        for k in range(length):
            z = self.step(z)
            if w is not None:
                z += w[k] @ self.process_t
            if v is not None and self.measurement_t.size:
                z += v[k] @ self.measurement_t
            errors = z[:, : self.nodes * self.n].reshape(runs, self.nodes, self.n)
            squared[k] = np.einsum("rbk,rbk->rb", errors, errors)
        return z, squared

    def step(self, z: Matrix) -> Matrix:
        """z(t+1) of every run without its noise."""
        return z @ self.transition_t


class RandomDelayRecursion(DelayedRecursion):
    """``advance`` with each edge's delay drawn afresh every step and run from its law
    (:mod:`dse_engine.checks.random_delays`): z(t+1) = Z_0 z(t) + Σ_k E_k(d_k(t)) z(t) + G (w(t), v(t))."""

    def __init__(
        self,
        problem: Problem,
        gains: Gains,
        laws: Sequence[Sequence[float]],
        seed: int | np.random.SeedSequence | None = None,
    ):
        depth = max((len(law) - 1 for law in laws), default=0)
        super().__init__(problem, gains, [0] * len(problem.edges), depth)
        _, changes = late_changes(problem, gains, laws)
        n = problem.n_states
        self.laws = [np.asarray(law, dtype=float) / np.sum(law) for law in laws]
        # per edge: its first row of block i and, per delay d, (rows i of E_k(d))ᵀ
        self.changes = [
            (i * n, [E[i * n : (i + 1) * n].T.copy() for E in late])
            for (_, i), late in zip(problem.edges, changes, strict=True)
        ]
        self.rng = np.random.default_rng(seed)

    def step(self, z: Matrix) -> Matrix:
        following = z @ self.transition_t
        for (row, changes), law in zip(self.changes, self.laws, strict=True):
            drawn = self.rng.choice(len(law), size=z.shape[0], p=law)
            for d in range(1, len(law)):  # E_k(0) = 0
                late = drawn == d
                following[late, row : row + self.n] += z[late] @ changes[d]
        return following
