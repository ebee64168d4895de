"""The design problem in numeric form: plant, sensor nodes and communication graph.

A :class:`Problem` is validated once, when it is built, and is immutable after
that; everything downstream (analysis, Algorithm 1, verification, simulation)
may rely on its shapes. The notation follows the paper's section "Problem
Statement": x(t+1) = A x(t) + B u(t), y_i(t) = C_i x(t), and an edge
(source, target) means that ``target`` receives ``source``'s estimate each step.

A continuous-time plant (``time="continuous"``) is sampled once, here: the problem's
A, B and process noise are those of its zero-order-hold discretisation
(:mod:`dse_engine.model.sampling`), so that every later step works on the discrete
plant unchanged, and :attr:`Problem.sampling` keeps the continuous A_c, B_c and h.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.limits import ProblemLimits
from dse_engine.model.link_delays import MAX_RANDOM_DELAY_STATES, DelayLaw, delay_laws, fixed_delays
from dse_engine.model.loss_model import EdgeChains, edge_chains
from dse_engine.model.matrices import Matrix, as_matrix, check_magnitude, count
from dse_engine.model.noise import Noise, build_noise
from dse_engine.model.options import DesignOptions, LinkLossSpec, NoiseSpec
from dse_engine.model.sampling import Sampling, van_loan, zero_order_hold

Time = Literal["discrete", "continuous"]
TIMES: tuple[Time, ...] = ("discrete", "continuous")


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated design problem. Build it with :meth:`Problem.build`.

    Attributes
    ----------
    A : (n, n) array, of the discrete plant (for a continuous one, e^{A_c h})
    B : (n, m) array, ``m`` may be 0 (for a continuous plant, ∫₀ʰ e^{A_c s} ds B_c)
    C : tuple of (p_i, n) arrays, one per node; ``p_i = 0`` for a relay node
    node_ids : tuple of str, in the order of ``C``
    edges : tuple of (source index, target index) pairs into ``node_ids``
    options : DesignOptions
    noise : Noise or None, the discrete covariances (a continuous plant's process noise sampled)
    sampling : Sampling or None, the continuous plant and h when ``time="continuous"`` was given
    """

    A: Matrix
    B: Matrix
    C: tuple[Matrix, ...]
    node_ids: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]
    options: DesignOptions = field(default_factory=DesignOptions)
    noise: Noise | None = None  # options.noise, checked against the sizes
    sampling: Sampling | None = None

    @classmethod
    def build(
        cls,
        A: ArrayLike,
        C: Sequence[ArrayLike],
        edges: Iterable[tuple[str, str]] = (),
        *,
        B: ArrayLike | None = None,
        node_ids: Sequence[str] | None = None,
        options: DesignOptions | None = None,
        limits: ProblemLimits | None = None,
        time: Time = "discrete",
        sample_period: float | None = None,
    ) -> Problem:
        """Validate arrays and ids and return a :class:`Problem`.

        With ``time="continuous"``, A and B are A_c and B_c of ẋ = A_c x + B_c u,
        ``sample_period`` h > 0 is required, and the problem is their zero-order-hold
        discretisation, ``options.noise.process`` being the intensity Q_c (Van Loan).

        Raises
        ------
        ProblemError
            With every violation found, each naming its field in the problem
            document's spelling (``system.A``, ``nodes[3].C``, ``edges[2].target``).
        """
        limits = limits or ProblemLimits()
        errors: list[FieldError] = []
        a = as_matrix(A, "system.A", errors)
        n = None
        if a is not None and not check_magnitude(a, "system.A", errors):
            a = None
        if a is not None:
            if a.size == 0:
                errors.append(FieldError("system.A", "system.A is empty; it must be n×n with n ≥ 1"))
            elif a.shape[0] != a.shape[1]:
                errors.append(FieldError("system.A", f"system.A must be square, got {a.shape[0]}×{a.shape[1]}"))
            else:
                n = a.shape[0]
                if n > limits.max_states:
                    errors.append(
                        FieldError("system.A", f"system.A is {n}×{n}; at most {limits.max_states} states are allowed")
                    )
        shape = f"A is {n}×{n}" if n is not None else ""
        period = _sample_period(time, sample_period, errors)

        b = np.zeros((n or 0, 0))
        if B is not None and n is not None:
            checked = as_matrix(B, "system.B", errors, rows=n)
            if checked is not None and check_magnitude(checked, "system.B", errors):
                if checked.shape[1] > limits.max_inputs:
                    errors.append(
                        FieldError(
                            "system.B",
                            f"system.B has {checked.shape[1]} columns;"
                            f" at most {count(limits.max_inputs, 'input')} are allowed",
                        )
                    )
                b = checked

        ids = _check_node_ids(node_ids, len(C), errors)
        if len(C) == 0:
            errors.append(FieldError("nodes", "nodes is empty; at least one sensor node is required"))
        elif len(C) > limits.max_nodes:
            errors.append(FieldError("nodes", f"nodes has {len(C)} entries; at most {limits.max_nodes} are allowed"))
        elif n is not None and len(C) * n > limits.max_stacked_states:
            errors.append(
                FieldError(
                    "nodes",
                    f"N·n_x = {len(C)}·{n} = {len(C) * n} exceeds the limit of {limits.max_stacked_states}"
                    " stacked states, the most any design verifies in reasonable time (dense N·n_x × N·n_x work);"
                    " split the network, or reduce the plant's order",
                )
            )

        chosen = options or DesignOptions()
        cs: list[Matrix] = []
        for i, c in enumerate(C):
            name = f"nodes[{i}].C"
            checked = as_matrix(c, name, errors, columns=n, columns_reason=shape)
            if checked is None or not check_magnitude(checked, name, errors):
                continue
            if checked.shape[0] > limits.max_outputs_per_node:
                errors.append(
                    FieldError(
                        name,
                        f"{name} has {checked.shape[0]} rows;"
                        f" at most {count(limits.max_outputs_per_node, 'output')} per node",
                    )
                )
            cs.append(checked)

        edge_list = _check_edges(edges, ids, limits, errors)
        sampling = None
        if not errors and period is not None:
            sampling = Sampling(A=a, B=b, period=period)
            a, b = zero_order_hold(a, b, period)
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))) or not check_magnitude(a, "system.A", []):
                errors.append(
                    FieldError(
                        "system.sample_period",
                        f"e^(A·h) overflows for system.sample_period = {period:g}; take a shorter sample period",
                    )
                )
        noise = None
        if not errors and chosen.noise is not None:
            noise = _noise(chosen.noise, n, tuple(ids), tuple(c.shape[0] for c in cs), sampling, errors)
        if not errors and chosen.link_loss is not None:
            loss_probabilities(chosen.link_loss, ids, edge_list, errors, "options.link_loss")
        if not errors:
            _check_delays(chosen, ids, edge_list, n, errors)
        if errors:
            raise ProblemError(errors)
        return cls(
            A=a,
            B=b,
            C=tuple(cs),
            node_ids=tuple(ids),
            edges=tuple(edge_list),
            options=chosen,
            noise=noise,
            sampling=sampling,
        )

    @property
    def time(self) -> Time:
        """How the plant was given: "continuous" when this problem is a sampled continuous-time plant."""
        return "discrete" if self.sampling is None else "continuous"

    @property
    def sample_period(self) -> float | None:
        """h of a sampled continuous-time plant; None for a discrete one."""
        return None if self.sampling is None else self.sampling.period

    def given_plant(self) -> dict[str, Any]:
        """The plant as :meth:`build` was given it (``A``, ``B``, ``time``, ``sample_period``): for a sampled
        plant A_c and B_c, so that a problem rebuilt from it is sampled as this one was."""
        a, b = (self.A, self.B) if self.sampling is None else (self.sampling.A, self.sampling.B)
        return {"A": a, "B": b if self.n_inputs else None, "time": self.time, "sample_period": self.sample_period}

    def noise_of(self, spec: NoiseSpec, errors: list[FieldError], field: str = "options.noise") -> Noise | None:
        """``spec`` as this problem's covariances, violations appended to ``errors`` under ``field``; for a
        sampled plant ``spec.process`` is the intensity Q_c and the result holds its Van Loan sample."""
        outputs = tuple(c.shape[0] for c in self.C)
        return _noise(spec, self.n_states, self.node_ids, outputs, self.sampling, errors, field)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_nodes(self) -> int:
        return len(self.C)

    @property
    def stacked_states(self) -> int:
        """N·n_x, the side of the stacked error e, of Q and of S."""
        return self.n_nodes * self.n_states

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @cached_property
    def in_neighbours(self) -> tuple[tuple[int, ...], ...]:
        """For each node i, the nodes j with an edge j → i (the paper's 𝒩_i), in edge order."""
        return tuple(tuple(self.edges[k][0] for k in edges) for edges in self.in_edges)

    @cached_property
    def in_edges(self) -> tuple[tuple[int, ...], ...]:
        """For each node i, the indices k of the edges j → i, in edge order (so in step with in_neighbours)."""
        return self._edges_by_node(end=1)

    @cached_property
    def out_edges(self) -> tuple[tuple[int, ...], ...]:
        """For each node j, the indices k of the edges j → i, in edge order."""
        return self._edges_by_node(end=0)

    def _edges_by_node(self, end: int) -> tuple[tuple[int, ...], ...]:
        """The edge indices grouped by the node at ``end`` of each edge (0: its source, 1: its target)."""
        by_node: list[list[int]] = [[] for _ in range(self.n_nodes)]
        for k, edge in enumerate(self.edges):
            by_node[edge[end]].append(k)
        return tuple(tuple(edges) for edges in by_node)

    @cached_property
    def edge_of_block(self) -> dict[tuple[int, int], int]:
        """The index k of the edge j → i that block (i, j) of the error matrix S belongs to."""
        return {(target, source): k for k, (source, target) in enumerate(self.edges)}

    @cached_property
    def link_chains(self) -> EdgeChains | None:
        """options.link_loss as one loss chain per edge of :attr:`edges` (dse_engine.model.loss_model); None when
        it is not given."""
        if self.options.link_loss is None:
            return None
        errors: list[FieldError] = []
        chains = edge_chains(self.options.link_loss, self.node_ids, self.edges, errors, "options.link_loss")
        if errors:  # only for a Problem made without build() or with_options(), which check it
            raise ProblemError(errors)
        return chains

    @property
    def link_loss(self) -> Matrix | None:
        """options.link_loss as one (mean) loss probability per edge of :attr:`edges`; None when it is not given."""
        return None if self.link_chains is None else self.link_chains.mean_loss

    @property
    def bursty_loss(self) -> bool:
        """Whether options.link_loss has memory on some lossy edge (a Gilbert–Elliott chain with a + b ≠ 1): its
        exact figures are then those of the Markov jump error system (dse_engine.checks.markov_loss)."""
        return self.link_chains is not None and self.link_chains.has_memory

    @cached_property
    def link_delay_laws(self) -> tuple[DelayLaw, ...] | None:
        """options.link_delay as one law per edge of :attr:`edges` (the probabilities of 0, 1, … steps late; a
        fixed delay d has p_d = 1); None when not given or no message is ever late."""
        if self.options.link_delay is None:
            return None
        errors: list[FieldError] = []
        laws = delay_laws(self.options.link_delay, self.node_ids, self.edges, errors, "options.link_delay")
        if errors:  # only for a Problem made without build() or with_options(), which check it
            raise ProblemError(errors)
        return laws if any(len(law) > 1 for law in laws) else None

    @property
    def link_delays(self) -> tuple[int, ...] | None:
        """options.link_delay as steps per edge of :attr:`edges` when every delay is fixed; None when not given,
        zero on every edge, or random (then :attr:`random_delays`)."""
        laws = self.link_delay_laws
        return None if laws is None else fixed_delays(laws)

    @property
    def random_delays(self) -> tuple[DelayLaw, ...] | None:
        """options.link_delay's laws when some delay is random (dse_engine.checks.random_delays), else None."""
        laws = self.link_delay_laws
        return laws if laws is not None and fixed_delays(laws) is None else None

    @property
    def loses_messages(self) -> bool:
        """Whether some message may be lost: options.link_loss gives some edge a probability above 0 (a link_loss
        of zeros is given but loses nothing; :func:`dse_engine.studies.study.has_link_loss` tests whether it is
        given)."""
        return self.link_loss is not None and bool(np.any(self.link_loss > 0))

    def stacked_C(self, nodes: Iterable[int] | None = None) -> Matrix:
        """col(C_i) over ``nodes`` (all nodes by default); shape (Σ p_i, n)."""
        chosen = range(self.n_nodes) if nodes is None else nodes
        blocks = [self.C[i] for i in chosen]
        if not blocks:
            return np.zeros((0, self.n_states))
        return np.vstack(blocks)

    def with_options(self, options: DesignOptions) -> Problem:
        """The same problem with other options, checked as :meth:`build` checks them."""
        errors: list[FieldError] = []
        noise = None if options.noise is None else self.noise_of(options.noise, errors)
        if options.link_loss is not None:
            loss_probabilities(options.link_loss, self.node_ids, self.edges, errors, "options.link_loss")
        _check_delays(options, self.node_ids, self.edges, self.n_states, errors)
        if errors:
            raise ProblemError(errors)
        return Problem(self.A, self.B, self.C, self.node_ids, self.edges, options, noise, self.sampling)


def _check_delays(
    options: DesignOptions,
    node_ids: Sequence[str],
    edges: Sequence[tuple[int, int]],
    n_states: int,
    errors: list[FieldError],
) -> None:
    """options.link_delay's values, the size up to which random delays are analysed, and the options it cannot be
    combined with (yet)."""
    if options.link_delay is None:
        return
    laws = delay_laws(options.link_delay, node_ids, edges, errors, "options.link_delay")
    if not any(len(law) > 1 for law in laws):
        return
    depth = max(len(law) - 1 for law in laws)
    size = (depth + 1) * len(node_ids) * n_states + depth * n_states
    if fixed_delays(laws) is None and size > MAX_RANDOM_DELAY_STATES:
        errors.append(
            FieldError(
                "options.link_delay",
                f"random delays of up to {depth} steps make a delayed error system of {size} states; designs for"
                f" random delays are verified up to {MAX_RANDOM_DELAY_STATES} (dse_engine.checks.random_delays),"
                " so no design could be: shorten the longest delay, or design for fixed delays",
            )
        )
    for name, value in (("link_loss", options.link_loss), ("rate", options.rate)):
        if value is not None:
            errors.append(
                FieldError(
                    "options.link_delay",
                    f"options.link_delay cannot be combined with options.{name}: designs for late messages are"
                    " certified for delays alone",
                )
            )


def loss_probabilities(
    value: LinkLossSpec,
    node_ids: Sequence[str],
    edges: Sequence[tuple[int, int]],
    errors: list[FieldError],
    field: str,
) -> Matrix:
    """A link_loss as one mean loss probability per edge of ``edges`` (:func:`edge_chains`, whose checks it
    makes): a chain's stationary a/(a + b), a number's p."""
    return edge_chains(value, node_ids, edges, errors, field).mean_loss


def _sample_period(time: str, sample_period: float | None, errors: list[FieldError]) -> float | None:
    """h of a continuous-time plant; None for a discrete one, or when ``time`` and ``sample_period`` are wrong."""
    if time not in TIMES:
        errors.append(FieldError("system.time", f"system.time is '{time}'; it must be 'discrete' or 'continuous'"))
        return None
    if time == "discrete":
        if sample_period is not None:
            errors.append(
                FieldError(
                    "system.sample_period",
                    "system.sample_period is given but system.time is 'discrete' (the default): for a plant"
                    ' ẋ = A x + B u give "time": "continuous", else leave sample_period out',
                )
            )
        return None
    if sample_period is None:
        errors.append(
            FieldError(
                "system.sample_period",
                "system.sample_period is required when system.time is 'continuous': the period h > 0 of the"
                " zero-order-hold sampling",
            )
        )
        return None
    if not (np.isfinite(sample_period) and sample_period > 0):
        errors.append(
            FieldError("system.sample_period", f"system.sample_period is {sample_period}; it must be a number > 0")
        )
        return None
    return float(sample_period)


def _noise(
    spec: NoiseSpec,
    n_states: int,
    node_ids: tuple[str, ...],
    outputs: tuple[int, ...],
    sampling: Sampling | None,
    errors: list[FieldError],
    field: str = "options.noise",
) -> Noise | None:
    """The covariances of ``spec``; for a sampled plant the process noise Σ_w = ∫₀ʰ e^{A_c s} Q_c e^{A_cᵀ s} ds."""
    noise = build_noise(spec, n_states, node_ids, outputs, errors, field)
    if noise is None or sampling is None:
        return noise
    return Noise(process=van_loan(sampling.A, noise.process, sampling.period), measurement=noise.measurement)


def _check_node_ids(node_ids: Sequence[str] | None, n_nodes: int, errors: list[FieldError]) -> list[str]:
    if node_ids is None:
        return [str(i + 1) for i in range(n_nodes)]
    ids = [str(node_id) for node_id in node_ids]
    if len(ids) != n_nodes:
        errors.append(FieldError("nodes", f"{len(ids)} node ids were given for {n_nodes} output matrices"))
    seen: dict[str, int] = {}
    for i, node_id in enumerate(ids):
        if not node_id.strip():
            errors.append(FieldError(f"nodes[{i}].id", f"nodes[{i}].id is empty"))
        elif node_id in seen:
            errors.append(
                FieldError(f"nodes[{i}].id", f"nodes[{i}].id '{node_id}' duplicates nodes[{seen[node_id]}].id")
            )
        else:
            seen[node_id] = i
    return ids


def _check_edges(
    edges: Iterable[tuple[str, str]], ids: list[str], limits: ProblemLimits, errors: list[FieldError]
) -> list[tuple[int, int]]:
    index = {node_id: i for i, node_id in enumerate(ids)}
    result: list[tuple[int, int]] = []
    seen: dict[tuple[int, int], int] = {}
    edge_list = list(edges)
    if len(edge_list) > limits.max_edges:
        errors.append(
            FieldError("edges", f"edges has {len(edge_list)} entries; at most {limits.max_edges} are allowed")
        )
        return result
    for k, (source, target) in enumerate(edge_list):
        ends = []
        for end, node_id in (("source", source), ("target", target)):
            if str(node_id) not in index:
                errors.append(FieldError(f"edges[{k}].{end}", f"edges[{k}].{end} '{node_id}' is not a node"))
            ends.append(index.get(str(node_id)))
        if None in ends:
            continue
        pair = (ends[0], ends[1])
        if pair[0] == pair[1]:
            errors.append(
                FieldError(
                    f"edges[{k}]", f"edges[{k}] is a self-loop on '{source}'; a node always uses its own estimate"
                )
            )
        elif pair in seen:
            errors.append(
                FieldError(f"edges[{k}]", f"edges[{k}] repeats edges[{seen[pair]}] ('{source}' → '{target}')")
            )
        else:
            seen[pair] = k
            result.append(pair)
    return result
