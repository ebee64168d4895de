"""Observer gains of eq. (observer) and the error matrix they define.

Node i runs
    x̂_i(t+1) = A(ϖ_ii x̂_i + Σ_{j∈𝒩_i} ϖ_ij x̂_j) + B u + L_i (C_i x̂_i − y_i) + Σ_{j∈𝒩_i} M_ij (x̂_j − x̂_i),
so the stacked error e = col(x − x̂_i) obeys e(t+1) = S e(t) with
S = W⊗A + LC − M̄ (eq. (error_dynamics)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import block_diag

from dse_engine.errors import FieldError, GainsError
from dse_engine.matrices import Matrix, as_matrix
from dse_engine.problem import Problem


@dataclass(frozen=True, eq=False)
class Gains:
    """W (N×N), L_i (n×p_i) per node, and M_ij (n×n) per edge j → i.

    ``M[k]`` belongs to ``problem.edges[k]``; ``W[i, j]`` is ϖ_ij.
    """

    W: Matrix
    L: tuple[Matrix, ...]
    M: tuple[Matrix, ...]

    def to_document(self, problem: Problem) -> dict[str, Any]:
        ids = problem.node_ids
        return {
            "node_ids": list(ids),
            "W": self.W.tolist(),
            "L": {node_id: gain.tolist() for node_id, gain in zip(ids, self.L, strict=True)},
            "M": [
                {"source": ids[s], "target": ids[t], "M": gain.tolist()}
                for (s, t), gain in zip(problem.edges, self.M, strict=True)
            ],
        }

    @classmethod
    def from_document(cls, document: dict[str, Any], problem: Problem) -> Gains:
        """Read a gains document and check that it fits ``problem``.

        Raises
        ------
        GainsError
            Naming the first gain whose shape, node or edge does not match.
        """
        errors: list[FieldError] = []
        n, N = problem.n_states, problem.n_nodes
        ids = list(problem.node_ids)
        if list(document.get("node_ids", ids)) != ids:
            raise GainsError(f"gains.node_ids {document.get('node_ids')} differ from the problem's nodes {ids}")
        W = as_matrix(document.get("W", []), "gains.W", errors, rows=N, columns=N, columns_reason=f"N = {N}")
        L_doc = document.get("L", {})
        L = []
        for node_id, c in zip(ids, problem.C, strict=True):
            if c.shape[0] == 0:
                L.append(np.zeros((n, 0)))
                continue
            if node_id not in L_doc:
                raise GainsError(f"gains.L has no gain for node '{node_id}'")
            L.append(
                as_matrix(
                    L_doc[node_id],
                    f"gains.L['{node_id}']",
                    errors,
                    rows=n,
                    columns=c.shape[0],
                    columns_reason=f"node '{node_id}' has {c.shape[0]} outputs",
                )
            )
        by_edge = {(item.get("source"), item.get("target")): item.get("M") for item in document.get("M", [])}
        graph_edges = {(ids[s], ids[t]) for s, t in problem.edges}
        for source, target in by_edge:
            if (source, target) not in graph_edges:
                raise GainsError(f"gains.M has a gain for '{source}' → '{target}', which is not an edge of the graph")
        M = []
        for s, t in problem.edges:
            key = (ids[s], ids[t])
            if key not in by_edge:
                raise GainsError(f"gains.M has no gain for edge '{key[0]}' → '{key[1]}'")
            M.append(
                as_matrix(
                    by_edge[key],
                    f"gains.M['{key[0]}'→'{key[1]}']",
                    errors,
                    rows=n,
                    columns=n,
                    columns_reason=f"A is {n}×{n}",
                )
            )
        if errors:
            raise GainsError("; ".join(str(e) for e in errors))
        return cls(W=W, L=tuple(L), M=tuple(M))


def aggregated_coupling(problem: Problem, M: tuple[Matrix, ...]) -> Matrix:
    """M̄ of Theorem 1: block (i, i) = Σ_{j∈𝒩_i} M_ij, block (i, j) = −M_ij for an edge j → i."""
    n, N = problem.n_states, problem.n_nodes
    coupling = np.zeros((N * n, N * n))
    for (j, i), gain in zip(problem.edges, M, strict=True):
        coupling[i * n : (i + 1) * n, i * n : (i + 1) * n] += gain
        coupling[i * n : (i + 1) * n, j * n : (j + 1) * n] -= gain
    return coupling


def error_matrix(problem: Problem, gains: Gains) -> Matrix:
    """S = W⊗A + LC − M̄ of eq. (error_dynamics), built from the gains alone."""
    LC = block_diag(*gains.L) @ block_diag(*problem.C)
    return np.kron(gains.W, problem.A) + LC - aggregated_coupling(problem, gains.M)
