"""Consensus weights ϖ_ij for the observer's W, chosen after the design without changing S.

S = W⊗A + LC − M̄ depends on W and M only through the blocks
    (i, j), edge j → i:  ϖ_ij A + M_ij
    (i, i):              ϖ_ii A + L_i C_i − Σ_{j∈𝒩_i} M_ij,
so another W' with the same support and the same row sums gives the same S with
M'_ij = M_ij + (ϖ_ij − ϖ'_ij) A: the first block is unchanged by construction, and the
diagonal one changes by (Σ_k ϖ'_ik − Σ_k ϖ_ik) A = 0. The designs return W = I with all
coupling in M; :func:`reweight` moves the share ϖ'_ij A of each Z_ij = ϖ_ij A + M_ij into W.

Kinds (𝒩_i = the in-neighbours of i, d_i = |𝒩_i|; every row sums to 1, ϖ_ij = 0 off the graph):

- ``identity``: ϖ_ii = 1; the neighbours enter through M alone.
- ``uniform``: ϖ_ij = 1/(1 + d_i) for j ∈ 𝒩_i ∪ {i}: the plain average of what node i holds.
- ``metropolis``: the Metropolis–Hastings weights, with in-degrees for a directed graph:
  ϖ_ij = 1/(1 + max(d_i, d_j)) for j ∈ 𝒩_i, and ϖ_ii = 1 − Σ_{j∈𝒩_i} ϖ_ij (≥ 1/(1 + d_i) > 0).
  On a symmetric graph (every edge both ways) this is the usual symmetric, doubly stochastic
  choice; on a directed one W is row-stochastic, not symmetric.
"""

from __future__ import annotations

from typing import get_args

import numpy as np

from dse_engine.errors import GainsError
from dse_engine.model.gains import Gains, GainsLike, as_gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.options import WeightKind
from dse_engine.model.problem import Problem

KINDS: tuple[str, ...] = get_args(WeightKind)


def consensus_weights(problem: Problem, kind: WeightKind) -> Matrix:
    """W (N×N) of the given kind on the problem's graph: W[i, j] = ϖ_ij, rows summing to 1."""
    if kind not in KINDS:
        raise ValueError(f"weights must be one of {', '.join(KINDS)}, got {kind!r}")
    N = problem.n_nodes
    degree = [len(sources) for sources in problem.in_neighbours]
    W = np.zeros((N, N))
    for i, sources in enumerate(problem.in_neighbours):
        if kind == "uniform":
            W[i, [i, *sources]] = 1.0 / (1 + degree[i])
        elif kind == "metropolis":
            for j in sources:
                W[i, j] = 1.0 / (1 + max(degree[i], degree[j]))
            W[i, i] = 1.0 - W[i].sum()
        else:
            W[i, i] = 1.0
    return W


def reweight(problem: Problem, gains: GainsLike, kind: WeightKind) -> Gains:
    """The same observer (the same S) with W of the given kind; L is kept and each M_ij adjusted.

    The new W keeps the row sums of the old one (exactly 1 for the designs' W = I; within the
    solver's tolerance for a W from an SDP): the difference, if any, goes on the diagonal, where
    S could not absorb it. Raises :class:`GainsError` when ``gains.W`` has an entry off the graph,
    which no W of these kinds could reproduce.
    """
    gains = as_gains(problem, gains)
    W = consensus_weights(problem, kind)
    allowed = np.eye(problem.n_nodes, dtype=bool)
    for source, target in problem.edges:
        allowed[target, source] = True
    if np.any(gains.W[~allowed] != 0):
        i, j = np.argwhere((gains.W != 0) & ~allowed)[0]
        ids = problem.node_ids
        raise GainsError(
            f"gains.W[{i}][{j}] = {gains.W[i, j]:.3g} but there is no edge '{ids[j]}' → '{ids[i]}':"
            " no W on the graph keeps S"
        )
    W[np.diag_indices_from(W)] += gains.W.sum(axis=1) - W.sum(axis=1)
    M = tuple(
        gain + (gains.W[target, source] - W[target, source]) * problem.A
        for (source, target), gain in zip(problem.edges, gains.M, strict=True)
    )
    return Gains(W=W, L=gains.L, M=M)
