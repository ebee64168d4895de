"""Observer gains as files for MATLAB (``.mat``) and NumPy (``.npz``).

Both files hold the same variables, all float64 matrices unless said otherwise:

=======================  ==========  ===============================================
name                     shape       content
=======================  ==========  ===============================================
``W``                    N×N         consensus weights ϖ_ij of eq. (observer)
``L_<node>``             n×p_i       output-injection gain of each node (n×0 for a relay)
``M_<source>_<target>``  n×n         gain M_ij of each edge j → i (source j, target i)
``S``                    Nn×Nn       error matrix W⊗A + LC − M̄ of eq. (error_dynamics)
``A``, ``B``             n×n, n×m    the discrete plant the gains are for
``C_<node>``             p_i×n       each node's output matrix
``node_ids``             1×N / N     node ids in the order of W's rows (cell array of
                                     char in ``.mat``, string array in ``.npz``)
``edges``                E×2         (source, target) ids of each edge, same types
=======================  ==========  ===============================================

For a continuous-time plant (``system.time`` ``"continuous"``), ``A`` and ``B`` are its
zero-order-hold discretisation e^{A_c h} and ∫₀ʰ e^{A_c s} ds B_c, and three more are written:
``A_continuous`` (n×n) and ``B_continuous`` (n×m), the plant as given, and
``sample_period``, h (1×1 in ``.mat``, a 0-d array in ``.npz``).

Variable names, one rule for every id the problem accepts:

- ``.mat``: MATLAB names may hold only ASCII letters, digits and ``_``, start with a
  letter and have at most 63 characters. Each node id is therefore *sanitised*: every
  other character (``-``, ``.``, spaces, non-ASCII letters such as ``ü``) becomes ``_``,
  so node ``sensor-2.b`` gives ``L_sensor_2_b``; the ``L_`` / ``C_`` / ``M_`` prefix
  makes ids with a leading digit valid. A name longer than 63 characters keeps its
  first 54 and ends in ``_`` plus the first 8 hex digits of the SHA-1 of the full name.
- ``.npz``: keys are arbitrary strings, so the ids are kept as they are (``L_sensor-2.b``).
- Collisions, in both: the nodes take their names in the order of ``node_ids``, then
  the edges in the order of ``edges``; a name already taken gets ``_2`` (or ``_3``, …,
  the first not taken). So nodes ``a-b`` then ``a_b`` give ``L_a_b`` and ``L_a_b_2`` in
  ``.mat``; edges ``a`` → ``b_c`` and ``a_b`` → ``c`` give ``M_a_b_c`` and ``M_a_b_c_2``.
  A node's ``L_`` and ``C_`` names share the suffix.

Two tables say which variable belongs to which id: ``node_variables`` (N×2, the
names of node i's ``L`` and ``C`` in row i, the row of ``node_ids``) and
``edge_variables`` (E×1, the name of edge k's ``M``, the row of ``edges``); cell arrays
of char in ``.mat``, string arrays in ``.npz``. ``node_ids`` and ``edges`` keep the ids as they are.
"""

from __future__ import annotations

import hashlib
import io
import re
import zipfile
from dataclasses import dataclass

import numpy as np
import scipy.io

from dse_engine.errors import FieldError, GainsError
from dse_engine.model.gains import Gains, GainsDocument, GainsLike, as_gains, error_matrix
from dse_engine.model.problem import Problem

MATLAB_NAME_LIMIT = 63
_NOT_IN_NAME = re.compile(r"[^A-Za-z0-9_]")
_DIGEST_LENGTH = 8


@dataclass(frozen=True)
class VariableNames:
    """The per-node and per-edge variable names of an export, in problem order."""

    L: tuple[str, ...]  # one per node, as problem.node_ids
    C: tuple[str, ...]  # one per node
    M: tuple[str, ...]  # one per edge, as problem.edges


def sanitise(node_id: str) -> str:
    """Replace every character other than ASCII letters, digits and ``_`` by ``_``."""
    return _NOT_IN_NAME.sub("_", node_id)


def _within_limit(name: str, limit: int | None) -> str:
    if limit is None or len(name) <= limit:
        return name
    digest = hashlib.sha1(name.encode(), usedforsecurity=False).hexdigest()[:_DIGEST_LENGTH]
    return f"{name[: limit - _DIGEST_LENGTH - 1]}_{digest}"


class _Names:
    """Names handed out in order; one already taken gets the first free suffix ``_2``, ``_3``, …"""

    def __init__(self, limit: int | None) -> None:
        self.limit = limit
        self.taken: set[str] = set()

    def free(self, name: str) -> bool:
        return _within_limit(name, self.limit) not in self.taken

    def first_free(self, base: str, *prefixes: str) -> str:
        """``base`` or ``base_k``, the first whose name is free under every prefix."""
        candidate, k = base, 1
        while not all(self.free(prefix + candidate) for prefix in prefixes):
            k += 1
            candidate = f"{base}_{k}"
        return candidate

    def claim(self, name: str) -> str:
        name = _within_limit(name, self.limit)
        base, k = name, 1
        while name in self.taken:
            k += 1
            suffix = f"_{k}"
            name = base + suffix
            if self.limit is not None and len(name) > self.limit:
                name = base[: self.limit - len(suffix)] + suffix
        self.taken.add(name)
        return name


def variable_names(problem: Problem, format: str = "mat") -> VariableNames:
    """Names of the ``L_``, ``C_`` and ``M_`` variables of a ``.mat`` or ``.npz`` file, by the rule in the
    module docstring: every node id gets names, colliding ones a suffix."""
    mat = format == "mat"
    names = _Names(MATLAB_NAME_LIMIT if mat else None)
    parts = []
    for node_id in problem.node_ids:
        part = names.first_free(sanitise(node_id) if mat else node_id, "L_", "C_")
        names.claim(f"L_{part}")
        names.claim(f"C_{part}")
        parts.append(part)
    L = tuple(_within_limit(f"L_{part}", names.limit) for part in parts)
    C = tuple(_within_limit(f"C_{part}", names.limit) for part in parts)
    M = tuple(names.claim(f"M_{parts[s]}_{parts[t]}") for s, t in problem.edges)
    return VariableNames(L=L, C=C, M=M)


def _legacy_npz_names(problem: Problem) -> VariableNames:
    """The names of archives written before the name tables: sanitised ids, no suffixes."""
    parts = [sanitise(node_id) for node_id in problem.node_ids]
    return VariableNames(
        L=tuple(_within_limit(f"L_{part}", MATLAB_NAME_LIMIT) for part in parts),
        C=tuple(_within_limit(f"C_{part}", MATLAB_NAME_LIMIT) for part in parts),
        M=tuple(_within_limit(f"M_{parts[s]}_{parts[t]}", MATLAB_NAME_LIMIT) for s, t in problem.edges),
    )


def _check_fit(problem: Problem, gains: Gains) -> None:
    N, E = problem.n_nodes, len(problem.edges)
    if gains.W.shape != (N, N) or len(gains.L) != N or len(gains.M) != E:
        raise GainsError(
            f"the gains (W {gains.W.shape[0]}×{gains.W.shape[1]}, {len(gains.L)} L, {len(gains.M)} M) do not fit"
            f" the problem ({N} nodes, {E} edges)"
        )


def _matrices(problem: Problem, gains: GainsLike, names: VariableNames) -> dict[str, np.ndarray]:
    """Every numeric variable of an export, float64, by name."""
    gains = as_gains(problem, gains)
    _check_fit(problem, gains)
    arrays: dict[str, np.ndarray] = {"W": gains.W, "S": error_matrix(problem, gains), "A": problem.A, "B": problem.B}
    if problem.sampling is not None:
        sampling = problem.sampling
        arrays.update(A_continuous=sampling.A, B_continuous=sampling.B, sample_period=np.asarray(sampling.period))
    arrays.update(zip(names.L, gains.L, strict=True))
    arrays.update(zip(names.C, problem.C, strict=True))
    arrays.update(zip(names.M, gains.M, strict=True))
    return {name: np.asarray(value, dtype=np.float64) for name, value in arrays.items()}


def _edge_ids(problem: Problem) -> list[tuple[str, str]]:
    return [(problem.node_ids[s], problem.node_ids[t]) for s, t in problem.edges]


def gains_to_npz(problem: Problem, gains: GainsLike) -> bytes:
    """The gains of ``problem`` as an ``.npz`` archive (``numpy.load`` reads it without pickle).

    Variables and names as in the module docstring (the ids unchanged in the keys);
    ``node_ids`` is a string array of shape (N,), ``edges`` one of shape (E, 2),
    ``node_variables`` (N, 2) and ``edge_variables`` (E, 1).
    """
    names = variable_names(problem, "npz")
    arrays: dict[str, np.ndarray] = _matrices(problem, gains, names)
    arrays["node_ids"] = np.array(problem.node_ids, dtype=str)
    arrays["edges"] = np.array(_edge_ids(problem), dtype=str).reshape(len(problem.edges), 2)
    arrays["node_variables"] = np.array(list(zip(names.L, names.C, strict=True)), dtype=str).reshape(-1, 2)
    arrays["edge_variables"] = np.array(names.M, dtype=str).reshape(-1, 1)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _cell(rows: list[tuple[str, ...]], columns: int) -> np.ndarray:
    """An object array of str, which :func:`scipy.io.savemat` writes as a MATLAB cell array of char."""
    cell = np.empty((len(rows), columns), dtype=object)
    for i, row in enumerate(rows):
        for j, text in enumerate(row):
            cell[i, j] = text
    return cell


def gains_to_mat(problem: Problem, gains: GainsLike) -> bytes:
    """The gains of ``problem`` as a MATLAB ``.mat`` file (format 5, read by ``load`` and ``scipy.io.loadmat``).

    Variables and names as in the module docstring; ``node_ids`` is a 1×N cell array
    of char, ``edges`` an E×2 one, ``node_variables`` N×2 and ``edge_variables`` E×1.
    """
    names = variable_names(problem, "mat")
    variables: dict[str, np.ndarray] = _matrices(problem, gains, names)
    variables["node_ids"] = _cell([problem.node_ids], problem.n_nodes)
    variables["edges"] = _cell(_edge_ids(problem), 2)
    variables["node_variables"] = _cell(list(zip(names.L, names.C, strict=True)), 2)
    variables["edge_variables"] = _cell([(name,) for name in names.M], 1)
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, variables, format="5", do_compression=True)
    return buffer.getvalue()


def gains_from_npz(data: bytes, problem: Problem) -> Gains:
    """Read gains written by :func:`gains_to_npz` and check that they fit ``problem``.

    Raises
    ------
    GainsError
        When the archive is unreadable, was written for other nodes, or lacks or
        misshapes a gain.
    """
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            stored = {name: archive[name] for name in archive.files}
    except (ValueError, OSError, zipfile.BadZipFile) as error:
        raise GainsError(f"the data is not an .npz archive of gains: {error}") from None
    # Archives without the name tables were written with sanitised ids.
    names = variable_names(problem, "npz") if "node_variables" in stored else _legacy_npz_names(problem)

    ids = problem.node_ids
    if "node_ids" in stored and stored["node_ids"].tolist() != list(ids):
        stored_ids = stored["node_ids"].tolist()
        raise GainsError(f"the archive's node_ids {stored_ids} differ from the problem's nodes {list(ids)}")
    wanted = {"node_ids": "the node ids", "W": "the weights ϖ_ij"}
    wanted.update({name: f"L of node '{node_id}'" for node_id, name in zip(ids, names.L, strict=True)})
    wanted.update(
        {name: f"M of edge '{ids[s]}' → '{ids[t]}'" for (s, t), name in zip(problem.edges, names.M, strict=True)}
    )
    if missing := [name for name in wanted if name not in stored]:
        raise GainsError([FieldError(name, f"no such array in the archive ({wanted[name]})") for name in missing])
    document = GainsDocument(
        node_ids=list(ids),
        W=stored["W"].tolist(),
        L={node_id: stored[name].tolist() for node_id, name in zip(ids, names.L, strict=True)},
        M=[
            {"source": ids[s], "target": ids[t], "M": stored[name].tolist()}
            for (s, t), name in zip(problem.edges, names.M, strict=True)
        ],
    )
    return document.to_gains(problem)
