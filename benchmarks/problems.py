"""Scalable benchmark problems: N sensor nodes watching an n-state plant.

The plant has a random orthogonal basis and eigenvalues spread over (−1.5, 1.5] with
at least one outside the unit circle; node i measures the modal coordinate
i mod n, so the network is jointly detectable once N ≥ n and, for N = n,
marginally so (every node is needed), as in the paper's example.

Graphs:
- ``ring_problem``: the ring i → i+1 plus one chord, so the graph is strongly
  connected but not minimal;
- ``random_problem``: a ring through the nodes in a random order (so strongly
  connected) plus random extra edges, about ``extra`` per node.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from dse_engine import DesignOptions, Problem, ProblemLimits

# Benchmarks go past the service's size settings on purpose.
LIMITS = ProblemLimits(max_nodes=1_000, max_stacked_states=10_000)


def _plant(n_states: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    eigenvalues = rng.uniform(-1.5, 1.5, n_states)
    eigenvalues[0] = 1.5  # at least one unstable mode
    basis, _ = np.linalg.qr(rng.standard_normal((n_states, n_states)))
    return basis @ np.diag(eigenvalues) @ basis.T, basis


def ring_problem(n_nodes: int, n_states: int, seed: int = 0, options: DesignOptions | None = None) -> Problem:
    rng = np.random.default_rng(seed)
    A, basis = _plant(n_states, rng)
    C = [basis[:, [i % n_states]].T for i in range(n_nodes)]
    ids = [str(i + 1) for i in range(n_nodes)]
    edges = [(ids[i], ids[(i + 1) % n_nodes]) for i in range(n_nodes)] if n_nodes > 1 else []
    if n_nodes > 3:
        edges.append((ids[1], ids[3]))
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


def sensor_ring_problem(n_nodes: int, n_states: int, seed: int = 0, options: DesignOptions | None = None) -> Problem:
    """``ring_problem``'s plant and graph with node i measuring every modal coordinate j ≡ i (mod N), so that
    fewer nodes than states suffice (N·n_x = 60 with 4 nodes and 5 edges)."""
    rng = np.random.default_rng(seed)
    A, basis = _plant(n_states, rng)
    C = [basis[:, i::n_nodes].T for i in range(n_nodes)]
    ids = [str(i + 1) for i in range(n_nodes)]
    edges = [(ids[i], ids[(i + 1) % n_nodes]) for i in range(n_nodes)] + ([(ids[1], ids[3])] if n_nodes > 3 else [])
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


def random_problem(
    n_nodes: int, n_states: int, seed: int = 0, extra: float = 0.5, options: DesignOptions | None = None
) -> Problem:
    rng = np.random.default_rng(seed)
    A, basis = _plant(n_states, rng)
    C = [basis[:, [i % n_states]].T for i in range(n_nodes)]
    ids = [str(i + 1) for i in range(n_nodes)]
    order = rng.permutation(n_nodes)
    edges = {(int(order[k]), int(order[(k + 1) % n_nodes])) for k in range(n_nodes)} if n_nodes > 1 else set()
    wanted = len(edges) + round(extra * n_nodes)
    while n_nodes > 2 and len(edges) < min(wanted, n_nodes * (n_nodes - 1)):
        source, target = (int(v) for v in rng.choice(n_nodes, 2, replace=False))
        edges.add((source, target))
    return Problem.build(
        A, C, [(ids[s], ids[t]) for s, t in sorted(edges)], node_ids=ids, options=options, limits=LIMITS
    )


def unstable_ring_problem(
    seed: int, nodes: int = 3, states: int = 2, unstable: float = 1.6, options: DesignOptions | None = None
) -> Problem:
    """A ring (plus a chord 2 → 4 from 4 nodes) watching a plant with one unstable eigenvalue ±``unstable`` (the
    others in (−0.9, 0.9)) in a random orthonormal basis, node i measuring basis coordinate i mod ``states``."""
    rng = np.random.default_rng(seed)
    A = np.diag(rng.uniform(-0.9, 0.9, states))
    A[0, 0] = unstable * rng.choice([-1.0, 1.0])
    basis, _ = np.linalg.qr(rng.standard_normal((states, states)))
    A = basis @ A @ basis.T
    C = [basis[:, [i % states]].T for i in range(nodes)]
    ids = [str(i + 1) for i in range(nodes)]
    edges = [(ids[i], ids[(i + 1) % nodes]) for i in range(nodes)] + ([(ids[1], ids[3])] if nodes > 3 else [])
    return Problem.build(A, C, edges, node_ids=ids, options=options)


def lossy_ring_problem(nodes: int, seed: int = 3, radius: float = 1.5) -> Problem:
    """An unstable 3-state plant (ρ(A) = ``radius``) on a bidirectional ring, node i measuring coordinate i mod 3:
    its default design tolerates only 15–20 % loss per edge (benchmarks/lossy_design_benchmark.py)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    ids = [str(i + 1) for i in range(nodes)]
    edges = [(ids[i], ids[(i + 1) % nodes]) for i in range(nodes)]
    edges += [(ids[(i + 1) % nodes], ids[i]) for i in range(nodes)]
    return Problem.build(A, [np.eye(3)[[i % 3]] for i in range(nodes)], edges, node_ids=ids)


def oscillator_chain(masses: int, damping: float, period: float) -> np.ndarray:
    """A chain of ``masses`` unit masses joined by unit springs (the ends to walls) with light damping ``damping``,
    sampled by zero-order hold with ``period``: A = expm(A_c·h), 2·masses states (positions, then velocities)."""
    K = 2 * np.eye(masses) - np.eye(masses, k=1) - np.eye(masses, k=-1)
    A_c = np.block([[np.zeros((masses, masses)), np.eye(masses)], [-K, -damping * K - damping * np.eye(masses)]])
    return scipy.linalg.expm(A_c * period)


def stiff_chain_problem(options: DesignOptions | None = None) -> Problem:
    """Stiff (issue 31): a 10-state chain of lightly damped oscillators (ζ ≈ 0.01) sampled finely (h = 0.05), so
    every eigenvalue of A sits near 1, on a 4-node ring; node i measures the positions of masses i and i + 1
    (N·n_x = 40)."""
    A = oscillator_chain(5, 0.02, 0.05)
    C = [np.eye(10)[[i, i + 1]] for i in range(4)]
    ids = [str(i + 1) for i in range(4)]
    edges = [(ids[i], ids[(i + 1) % 4]) for i in range(4)]
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


def stiff_pair_problem(options: DesignOptions | None = None) -> Problem:
    """Stiff (issue 31): two lightly damped coupled oscillators (4 states, h = 0.1) on a 3-node ring; node 1
    measures the first position, node 2 the second, node 3 the first velocity (N·n_x = 12)."""
    A = oscillator_chain(2, 0.02, 0.1)
    C = [np.eye(4)[[0]], np.eye(4)[[1]], np.eye(4)[[2]]]
    ids = ["1", "2", "3"]
    edges = [("1", "2"), ("2", "3"), ("3", "1")]
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


def sparse_chain_problem(options: DesignOptions | None = None) -> Problem:
    """Stiff (issue 31): the 10-state chain with lighter damping (0.002) and h = 0.05 on a 4-node ring, each node
    measuring one position (masses 1, 3, 5, 2); the earlier descent ended 1.1 % above the floor (N·n_x = 40)."""
    A = oscillator_chain(5, 0.002, 0.05)
    C = [np.eye(10)[[k]] for k in (0, 2, 4, 1)]
    ids = [str(i + 1) for i in range(4)]
    edges = [(ids[i], ids[(i + 1) % 4]) for i in range(4)]
    return Problem.build(A, C, edges, node_ids=ids, options=options, limits=LIMITS)


STIFF_PROBLEMS = {
    "stiff_chain": stiff_chain_problem,
    "sparse_chain": sparse_chain_problem,
    "stiff_pair": stiff_pair_problem,
}


def hard_ring_problem(seed: int, options: DesignOptions | None = None) -> Problem:
    """A ring of 4–5 nodes where node 1 alone sees a fast unstable mode (6 ≤ |λ| ≤ 12), as in the paper's G_a.

    A is diagonal; node i measures mode i only, so every node is needed and the
    fast mode's information reaches the others only around the ring. Solvable by
    construction: the block-diagonal design succeeds for the paper's numbers.
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 6))
    eigenvalues = rng.uniform(-3.0, 3.0, n)
    eigenvalues[0] = rng.choice([-1.0, 1.0]) * rng.uniform(6.0, 12.0)
    order = rng.permutation(n)  # where the fast mode sits on the ring
    A = np.diag(eigenvalues[order])
    C = [np.eye(n)[[i]] for i in range(n)]
    ids = [str(i + 1) for i in range(n)]
    edges = [(ids[i], ids[(i + 1) % n]) for i in range(n)]
    return Problem.build(A, C, edges, node_ids=ids, options=options)


if __name__ == "__main__":
    # python benchmarks/problems.py hard-ring SEED > hard_ring.json: the problem document of one hard ring.
    import json
    import sys

    from dse_engine.model.document import problem_to_document

    if len(sys.argv) != 3 or sys.argv[1] != "hard-ring":
        sys.exit("usage: python benchmarks/problems.py hard-ring SEED")
    print(json.dumps(problem_to_document(hard_ring_problem(int(sys.argv[2])))))
