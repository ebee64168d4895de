"""Plants whose every node estimates tens of states: relative-measurement formations and coupled chains.

- ``relative_ring(agents)``: a ring of agents in the plane, 2 states each (the position), A = I (a random walk
  under process noise I); agent i measures its position relative to its two ring neighbours (4 outputs), agent 0
  also its own position; each agent receives its two neighbours' estimates. N = agents nodes, n_x = 2·agents.
- ``relative_chain(agents)``: the same on a path (the ends have one neighbour), the first agent anchored: hop
  distances up to agents − 1.
- ``coupled_chain(nodes, subsystems)``: a chain of ``subsystems`` lightly damped oscillators (2 states each:
  position and velocity; unit masses, unit springs between neighbours and to the walls at both ends, damping
  0.1), sampled by zero-order hold at h = 0.1 (every |λ(A)| within 1 % of 1); node k measures the positions of
  its own contiguous share of the subsystems and receives from its two chain neighbours. n_x = 2·subsystems.
Process and measurement noise I throughout.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from dse_engine import DesignOptions, Problem, ProblemLimits
from dse_engine.model.options import NoiseSpec

LIMITS = ProblemLimits(max_states=1_000, max_nodes=1_000, max_stacked_states=100_000, max_outputs_per_node=1_000)
DIMENSIONS = 2  # states per agent: its position in the plane


def _relative_measurements(agents: int, neighbours: list[list[int]], anchored: int = 0) -> list[np.ndarray]:
    n = DIMENSIONS * agents
    block = np.eye(DIMENSIONS)
    C = []
    for i in range(agents):
        rows = []
        for j in neighbours[i]:
            row = np.zeros((DIMENSIONS, n))
            row[:, DIMENSIONS * i : DIMENSIONS * (i + 1)] = block
            row[:, DIMENSIONS * j : DIMENSIONS * (j + 1)] = -block
            rows.append(row)
        if i == anchored:
            row = np.zeros((DIMENSIONS, n))
            row[:, DIMENSIONS * i : DIMENSIONS * (i + 1)] = block
            rows.append(row)
        C.append(np.vstack(rows))
    return C


def _build(A, C, neighbours, options: DesignOptions | None) -> Problem:
    ids = [str(i + 1) for i in range(len(C))]
    edges = [(ids[j], ids[i]) for i, near in enumerate(neighbours) for j in near]
    options = options or DesignOptions()
    if options.noise is None:
        options = options.model_copy(update={"noise": NoiseSpec(process=1.0, measurement=1.0)})
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


def relative_ring(agents: int, options: DesignOptions | None = None) -> Problem:
    neighbours = [[(i - 1) % agents, (i + 1) % agents] for i in range(agents)]
    return _build(np.eye(DIMENSIONS * agents), _relative_measurements(agents, neighbours), neighbours, options)


def relative_chain(agents: int, options: DesignOptions | None = None) -> Problem:
    neighbours = [[j for j in (i - 1, i + 1) if 0 <= j < agents] for i in range(agents)]
    return _build(np.eye(DIMENSIONS * agents), _relative_measurements(agents, neighbours), neighbours, options)


SPRING, DAMPING, SAMPLE_PERIOD = 1.0, 0.1, 0.1


def coupled_chain(
    nodes: int, subsystems: int, options: DesignOptions | None = None, damping: float = DAMPING
) -> Problem:
    if subsystems < nodes:
        raise ValueError("coupled_chain: every node needs at least one subsystem to measure")
    n = 2 * subsystems
    stiffness = SPRING * (2 * np.eye(subsystems) - np.eye(subsystems, k=1) - np.eye(subsystems, k=-1))
    continuous = np.block(
        [[np.zeros((subsystems, subsystems)), np.eye(subsystems)], [-stiffness, -damping * np.eye(subsystems)]]
    )
    A = expm(continuous * SAMPLE_PERIOD)  # states ordered (positions, velocities)
    shares = np.array_split(np.arange(subsystems), nodes)
    C = []
    for share in shares:
        c = np.zeros((len(share), n))
        c[np.arange(len(share)), share] = 1.0
        C.append(c)
    neighbours = [[j for j in (i - 1, i + 1) if 0 <= j < nodes] for i in range(nodes)]
    return _build(A, C, neighbours, options)
