"""Observer gains of eq. (observer) and the error matrix they define.

Node i runs
    x̂_i(t+1) = A(ϖ_ii x̂_i + Σ_{j∈𝒩_i} ϖ_ij x̂_j) + B u + L_i (C_i x̂_i − y_i) + Σ_{j∈𝒩_i} M_ij (x̂_j − x̂_i),
so the stacked error e = col(x − x̂_i) obeys e(t+1) = S e(t) with
S = W⊗A + LC − M̄ (eq. (error_dynamics)).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from scipy.linalg import block_diag

from dse_engine.errors import FieldError, GainsError, field_path
from dse_engine.model.matrices import Matrix, MatrixRows, as_matrix
from dse_engine.model.problem import Problem


class EdgeGain(BaseModel):
    model_config = ConfigDict(frozen=True)

    source: str = Field(description="The sending node j.")
    target: str = Field(description="The receiving node i.")
    M: MatrixRows = Field(description="M_ij, n×n.")


class GainsDocument(BaseModel):
    """The gains as JSON: W, L_i per node id, M_ij per edge. Floats round-trip exactly."""

    model_config = ConfigDict(frozen=True)

    node_ids: list[str] = Field(description="The nodes, in the order of the rows and columns of W.")
    W: MatrixRows = Field(description="The consensus weights ϖ_ij, N×N; rows sum to 1.")
    L: dict[str, MatrixRows] = Field(description="L_i per node id (n×p_i; n×0 for a relay node).")
    M: list[EdgeGain] = Field(description="M_ij per edge j → i.")

    def to_gains(self, problem: Problem) -> Gains:
        """The numeric gains, checked against ``problem``.

        Raises
        ------
        GainsError
            With every gain whose shape, node or edge does not match.
        """
        errors: list[FieldError] = []
        n, N = problem.n_states, problem.n_nodes
        ids = list(problem.node_ids)
        if self.node_ids != ids:
            message = f"gains.node_ids {self.node_ids} differ from the problem's nodes {ids}"
            raise GainsError([FieldError("gains.node_ids", message)])
        W = as_matrix(self.W, "gains.W", errors, rows=N, columns=N, columns_reason=f"N = {N}")
        L = []
        for node_id, c in zip(ids, problem.C, strict=True):
            if c.shape[0] == 0:
                L.append(np.zeros((n, 0)))
                continue
            field = f"gains.L['{node_id}']"
            if node_id not in self.L:
                errors.append(FieldError("gains.L", f"gains.L has no gain for node '{node_id}'"))
                continue
            reason = f"node '{node_id}' has {c.shape[0]} outputs"
            L.append(as_matrix(self.L[node_id], field, errors, rows=n, columns=c.shape[0], columns_reason=reason))
        by_edge = {(item.source, item.target): item.M for item in self.M}
        graph_edges = {(ids[s], ids[t]) for s, t in problem.edges}
        for k, (source, target) in enumerate(by_edge):
            if (source, target) not in graph_edges:
                errors.append(
                    FieldError(
                        f"gains.M[{k}]",
                        f"gains.M[{k}] is a gain for '{source}' → '{target}', which is not an edge of the graph",
                    )
                )
        M = []
        for s, t in problem.edges:
            key = (ids[s], ids[t])
            field = f"gains.M['{key[0]}'→'{key[1]}']"
            if key not in by_edge:
                errors.append(FieldError("gains.M", f"gains.M has no gain for edge '{key[0]}' → '{key[1]}'"))
                continue
            M.append(as_matrix(by_edge[key], field, errors, rows=n, columns=n, columns_reason=f"A is {n}×{n}"))
        if errors:
            raise GainsError(errors)
        return Gains(W=W, L=tuple(L), M=tuple(M))


@dataclass(frozen=True, eq=False)
class Gains:
    """W (N×N), L_i (n×p_i) per node, and M_ij (n×n) per edge j → i: the numeric form.

    ``M[k]`` belongs to ``problem.edges[k]``; ``W[i, j]`` is ϖ_ij.
    """

    W: Matrix
    L: tuple[Matrix, ...]
    M: tuple[Matrix, ...]

    @classmethod
    def from_document(cls, document: Mapping[str, Any] | GainsDocument, problem: Problem) -> Gains:
        """Read a gains document (a dict as JSON gives it) and check it against ``problem``.

        Raises
        ------
        GainsError
            Naming every field that does not parse or does not fit.
        """
        if not isinstance(document, GainsDocument):
            try:
                document = GainsDocument.model_validate(document)
            except ValidationError as error:
                paths = [("gains." + field_path(item["loc"]), item["msg"]) for item in error.errors()]
                raise GainsError([FieldError(path, f"{path}: {message}") for path, message in paths]) from None
        return document.to_gains(problem)

    def to_document(self, problem: Problem) -> GainsDocument:
        ids = problem.node_ids
        return GainsDocument(
            node_ids=list(ids),
            W=self.W.tolist(),
            L={node_id: gain.tolist() for node_id, gain in zip(ids, self.L, strict=True)},
            M=[
                EdgeGain(source=ids[s], target=ids[t], M=gain.tolist())
                for (s, t), gain in zip(problem.edges, self.M, strict=True)
            ],
        )


GainsLike = Gains | GainsDocument


def as_gains(problem: Problem, gains: GainsLike) -> Gains:
    """Numeric gains from either form, so that a result's gains document can be used as it is."""
    return gains if isinstance(gains, Gains) else gains.to_gains(problem)


def aggregated_coupling(problem: Problem, M: tuple[Matrix, ...]) -> Matrix:
    """M̄ of Theorem 1: block (i, i) = Σ_{j∈𝒩_i} M_ij, block (i, j) = −M_ij for an edge j → i."""
    n, N = problem.n_states, problem.n_nodes
    coupling = np.zeros((N * n, N * n))
    for (j, i), gain in zip(problem.edges, M, strict=True):
        coupling[i * n : (i + 1) * n, i * n : (i + 1) * n] += gain
        coupling[i * n : (i + 1) * n, j * n : (j + 1) * n] -= gain
    return coupling


def error_matrix(problem: Problem, gains: GainsLike) -> Matrix:
    """S = W⊗A + LC − M̄ of eq. (error_dynamics), built from the gains alone."""
    gains = as_gains(problem, gains)
    LC = block_diag(*gains.L) @ block_diag(*problem.C)
    return np.kron(gains.W, problem.A) + LC - aggregated_coupling(problem, gains.M)
