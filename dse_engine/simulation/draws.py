"""Random draws shared by every stochastic run: process noise, measurement noise, lost messages.

Lost messages follow each edge's loss chain (:class:`~dse_engine.model.loss_model.EdgeChains`): edge k loses
its message at step t when u_k(t) < Pr(lost | lost at t − 1), with u uniform, and at step 0 when
u_k(0) < a/(a + b), the stationary start. For independent loss (a = p, b = 1 − p) both thresholds are p, so the
draws are those of independent loss, number for number.

Each kind comes from its own child of ``SeedSequence(seed)`` and is drawn in time
order, one chunk of steps at a time. A Generator fills arrays in C order, so the
numbers do not depend on the chunk length, and two estimators fed from the same
seed see the same w(t), v(t) and the same lost messages, whatever they do with
them. Covariances enter as factors F with F Fᵀ = Σ (from the eigendecomposition,
so a singular Σ is fine): w = F_w z, z ~ N(0, I).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.linalg import block_diag

from dse_engine.model.loss_model import EdgeChains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise

# About this many floats (8 MB) in each work array of a chunk of steps, so memory stays flat in T.
CHUNK_FLOATS = 1_000_000
MAX_CHUNK_STEPS = 1024


def factor(covariance: Matrix) -> Matrix:
    """F with F Fᵀ = Σ for a symmetric positive semidefinite Σ."""
    if covariance.size == 0:
        return covariance.copy()
    values, vectors = np.linalg.eigh((covariance + covariance.T) / 2)
    return vectors * np.sqrt(np.clip(values, 0.0, None))


class Draws:
    """The draws of ``runs`` runs over ``steps`` steps, handed out in chunks."""

    def __init__(
        self, noise: Noise | None, loss: np.ndarray | EdgeChains, runs: int, steps: int, seed: int, width: int
    ):
        """``loss`` is each edge's loss chain, or its probability of losing a message (independent loss);
        ``width`` sizes the chunks."""
        self.runs, self.steps = runs, steps
        self.chains = loss if isinstance(loss, EdgeChains) else EdgeChains.independent(loss)
        self.loss = self.chains.mean_loss
        self._lost: np.ndarray | None = None  # (runs, E): the last step's losses, for the chains' next step
        self.process = None if noise is None or not np.any(noise.process) else factor(noise.process)
        sensing = noise is not None and any(np.any(sigma) for sigma in noise.measurement)
        # One factor per node, so that v_i(t) depends on node i's own draws only.
        self.measurement = block_diag(*(factor(sigma) for sigma in noise.measurement)) if sensing else None
        w_seed, v_seed, loss_seed = np.random.SeedSequence(seed).spawn(3)
        self._w, self._v, self._loss = (np.random.default_rng(s) for s in (w_seed, v_seed, loss_seed))
        self.lost_messages = np.zeros(self.loss.size, dtype=np.int64)  # per edge, over the chunks handed out
        self.sent_messages = 0  # per edge
        per_step = runs * max(width, 1)
        self.chunk_steps = int(np.clip(CHUNK_FLOATS // per_step, 1, MAX_CHUNK_STEPS))

    def realised_loss_rate(self) -> float | None:
        """Lost messages over messages sent, on every edge together; None without edges."""
        if self.loss.size == 0:
            return None
        return float(self.lost_messages.sum() / max(self.sent_messages * self.loss.size, 1))

    def chunks(self) -> Iterator[tuple[int, int, Matrix | None, Matrix | None, np.ndarray | None]]:
        """(start, length, w, v, lost) for consecutive chunks covering steps 0..steps−1."""
        lossy = bool(np.any(self.loss > 0))
        for start in range(0, self.steps, self.chunk_steps):
            c = min(self.chunk_steps, self.steps - start)
            w = v = lost = None
            if self.process is not None:
                w = self._w.standard_normal((c, self.runs, self.process.shape[1])) @ self.process.T
            if self.measurement is not None:
                v = self._v.standard_normal((c, self.runs, self.measurement.shape[1])) @ self.measurement.T
            if lossy:
                lost = self._lost_messages(self._loss.random((c, self.runs, self.loss.size)))
                self.lost_messages += lost.sum(axis=(0, 1))
            self.sent_messages += c * self.runs
            yield start, c, w, v, lost

    def _lost_messages(self, uniform: np.ndarray) -> np.ndarray:
        """Which messages are lost in a chunk, (c, runs, E), from uniform draws of the same shape."""
        if not self.chains.has_memory:
            return uniform < self.loss
        lost = np.empty(uniform.shape, dtype=bool)
        for t in range(uniform.shape[0]):
            threshold = self.loss if self._lost is None else self.chains.loss_after(self._lost)
            lost[t] = self._lost = uniform[t] < threshold
        return lost
