"""What each program of the ladder costs, planned from the problem's dimensions before anything is built.

:func:`sizes` gives the compiled SDP of a program exactly as cvxpy hands it to the solver (``get_problem_data``):
its scalar variables (a symmetric k×k variable counts k(k+1)/2), the sides of its PSD cones in cvxpy's order, and
its equality rows; from the dimensions alone, N nodes, n = n_x states, p_i outputs of node i, E edges, whether
node i's measurement noise is nonzero (the min-variance Schur blocks) and the lossy edges (options.link_loss).
:func:`estimate` turns them into a :class:`Footprint`, the peak memory and a rough wall time, by a model fitted
to measured runs (the constants below, and the command that measured them).

With d = N·n and s(k) = k(k+1)/2, the programs (dse_engine.synthesis.block_program, ccl):

- block-diagonal feasibility (the robust start, the bisection): N·s(n) + n·Σp_i + E·n² variables; one cone of
  side 2d (the LMI), then N of side n (Q̃_i ⪰ I). With m lossy edges: cones 2d + m·n and 2d, then the N.
- the margin program (the rate descent): the same variables and one more (t); cones 2d, then N of side n.
- min-variance: the block variables and s(p_i) for Y_i of each noisy node; cones 2d (2d + m·n and 2d with loss),
  then n + p_i per noisy node.
- factor width: the block variables and 2E·s(n) (Γ, Δ); cones N of side n, the Schur cones (min-variance),
  then E + N of side 2n.
- Algorithm 1 (lmi_start, ccl): 2·s(d) + N + E + n·Σp_i + E·n² variables; cones 2d, 2d, d; N equality rows.
- the mode-coupled program of bursty loss (K bursty edges, m' memoryless lossy ones): the block variables, 2^K + 1
  full P of s(d) and t; cones 2^K of side 2d + m'·n, then 2d, then N of side n. Every P_m enters every mode LMI,
  so the KKT system is dense in the V = (2^K + 1)·s(d) entries of the P's: its metric is V², its time fitted on
  four solves (8 to 64 modes, 0.5 to 490 s) and its memory not measured (twice the dense V × V block).

Memory. Clarabel's interior-point method factors a KKT system in which every PSD cone of side k is a dense
s(k)×s(k) block, after a chordal decomposition of the big LMI along the sparsity of Q and QS. The size metric is
therefore Σ s(k)² over the small cones and over the cliques of the LMI's decomposition (:func:`lmi_cliques`, by
minimum-degree elimination on its block graph; the full-Q programs of Algorithm 1 are dense, their cones whole).
Peak RSS of the whole process is fitted as base + slope·metric (:data:`MODELS`). The programs without an SDP are
dense linear algebra on m = N·n, their metric the floats they hold: the verification (a Stein solve and
eigenvalues, a few m×m matrices), the descent on the exact MSE (two Stein solves an evaluation, and BFGS's inverse
Hessian over θ = n·Σp_i + E·n² gains: about 5θ² floats up to :data:`DENSE_METRIC_UP_TO` gains, an L-BFGS memory of
20θ above, where the descent is to switch), the ρ(S) polish (eigenvectors of S, scipy's dense BFGS over θ), and the
forthcoming blue start (a fixed point of a covariance recursion: about 10 m×m matrices, an m³ step an iteration;
not measured yet). Every SDP rung also verifies its gains: its estimate is the larger of the two.

The descent on the exact Markov MSE under bursty loss (its rung's settings give the map's u unknowns and the
M·D² floats of one mode tuple) forms the map on every basis tuple each evaluation: about 4·u·M·D² + 2·u² floats
(196 MB measured at u = 1760, M = 32, D = 10) and 3·10⁻⁷·u² s (0.66–1 s there, one BLAS thread).

Time is a power law scale·metric^power fitted alike, times the solves a rung typically makes; it is rough (a
busy machine doubles it) and meant for "seconds or hours", not for deadlines.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dse_engine.model.problem import Problem

MB = 2**20
FLOAT = 8  # bytes


@dataclass(frozen=True)
class Footprint:
    """A program's estimated peak memory (MB, the whole process) and rough wall time (s)."""

    memory_mb: float
    seconds: float

    def to_dict(self) -> dict[str, float]:
        return {"memory_mb": round(self.memory_mb), "seconds": _round(self.seconds)}

    def describe(self) -> str:
        return f"~{_memory(self.memory_mb)}, ~{_duration(self.seconds)}"


@dataclass(frozen=True)
class Sizes:
    """The compiled program of a rung (an SDP) or its dense work (the programs without one)."""

    variables: int  # scalar variables of the compiled SDP (θ for a descent, m for dense work)
    cone_sides: tuple[int, ...] = ()  # PSD cones, in cvxpy's order
    equalities: int = 0  # zero-cone rows
    metric: float = 0.0  # the model's size metric (module docstring)

    @property
    def rows(self) -> int:
        """Rows of the constraint matrix: the equalities and s(k) per PSD cone."""
        return self.equalities + sum(_s(k) for k in self.cone_sides)


def _s(k: int) -> int:
    return k * (k + 1) // 2


@dataclass(frozen=True)
class Dimensions:
    """What the sizes depend on: N, n, the outputs of each node, the edges (source, target), which nodes have
    nonzero measurement noise, how many edges lose messages."""

    nodes: int
    states: int
    outputs: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    noisy: tuple[bool, ...]
    lossy_edges: int = 0
    bursty_edges: int = 0  # lossy edges whose loss has memory (a Gilbert–Elliott chain with a + b ≠ 1)

    @classmethod
    def of(cls, problem: Problem) -> Dimensions:
        outputs = tuple(int(c.shape[0]) for c in problem.C)
        noise = problem.noise
        noisy = tuple(p > 0 and noise is not None and bool(noise.measurement[i].any()) for i, p in enumerate(outputs))
        lossy = int((problem.link_loss > 0).sum()) if problem.loses_messages else 0
        bursty = int(problem.link_chains.bursty.sum()) if problem.bursty_loss else 0
        edges = tuple((int(s), int(t)) for s, t in problem.edges)
        return cls(problem.n_nodes, problem.n_states, outputs, edges, noisy, lossy, bursty)

    @property
    def stacked(self) -> int:
        return self.nodes * self.states

    @property
    def gains(self) -> int:
        """θ: the free entries of the structured gains, n·Σp_i + E·n² (W is held fixed)."""
        return self.states * sum(self.outputs) + len(self.edges) * self.states**2

    @property
    def block_variables(self) -> int:
        """Q̃_i (symmetric), G̃_i, H̃_ij."""
        return self.nodes * _s(self.states) + self.gains


# The SDP each program solves, by the name of its history rows.
FEASIBLE, MARGIN, MIN_VARIANCE_SDP = "feasible", "margin", "min_variance"
FACTOR_WIDTH_SDP, FACTOR_WIDTH_MIN_VARIANCE_SDP, FULL_Q = "factor_width", "factor_width_min_variance", "full_q"
MARKOV = "markov"
SDP_OF = {
    "block_diagonal": FEASIBLE,
    "lossless_default": FEASIBLE,  # the same SDP without loss (estimated with the lossy one's sizes: above it)
    "rate_retry": FEASIBLE,
    "continuation": FEASIBLE,
    "margin_retry": FEASIBLE,
    "scs_retry": FEASIBLE,
    "bisection": FEASIBLE,
    "bisection_retry": FEASIBLE,
    "rate_descent": MARGIN,
    "min_variance": MIN_VARIANCE_SDP,
    "min_variance_rescaled": MIN_VARIANCE_SDP,
    "min_variance_scs": MIN_VARIANCE_SDP,
    "factor_width": FACTOR_WIDTH_SDP,
    "factor_width_min_variance": FACTOR_WIDTH_MIN_VARIANCE_SDP,
    "lmi_start": FULL_Q,
    "ccl": FULL_Q,
    "markov_program": MARKOV,
}


def sdp_sizes(dims: Dimensions, sdp: str) -> Sizes:
    """The compiled SDP ``sdp`` (a value of :data:`SDP_OF`) of a problem of dimensions ``dims``."""
    N, n, d = dims.nodes, dims.states, dims.stacked
    if sdp == FULL_Q:
        variables = 2 * _s(d) + N + len(dims.edges) + dims.gains
        return Sizes(variables, (2 * d, 2 * d, d), N)
    if sdp == MARKOV:
        modes, memoryless = 2**dims.bursty_edges, dims.lossy_edges - dims.bursty_edges
        cones = (2 * d + memoryless * n,) * modes + (2 * d,) + (n,) * N
        return Sizes(dims.block_variables + (modes + 1) * _s(d) + 1, cones)
    schur = tuple(n + p for p, noisy in zip(dims.outputs, dims.noisy, strict=True) if noisy)
    wells = sum(_s(p) for p, noisy in zip(dims.outputs, dims.noisy, strict=True) if noisy)  # the Y_i
    variables = dims.block_variables
    if sdp in (FACTOR_WIDTH_SDP, FACTOR_WIDTH_MIN_VARIANCE_SDP):
        variables += 2 * len(dims.edges) * _s(n)
        cones = (n,) * N + (schur if sdp == FACTOR_WIDTH_MIN_VARIANCE_SDP else ()) + (2 * n,) * (len(dims.edges) + N)
        return Sizes(variables + (wells if sdp == FACTOR_WIDTH_MIN_VARIANCE_SDP else 0), cones)
    lmi = (2 * d + dims.lossy_edges * n, 2 * d) if dims.lossy_edges else (2 * d,)
    if sdp == MIN_VARIANCE_SDP:
        return Sizes(variables + wells, lmi + schur)
    if sdp == MARGIN:
        return Sizes(variables + 1, lmi + (n,) * N)
    return Sizes(variables, lmi + (n,) * N)


def lmi_cliques(dims: Dimensions, lossy: bool = False) -> list[int]:
    """The sides of the cliques of the chordal decomposition of the big LMI's sparsity, in n×n blocks, by
    minimum-degree elimination on its block graph: blocks 0…N−1 the top (Q), N…2N−1 the bottom (QS), bottom i
    coupled with top j where (QS)_ij ≠ 0 (j = i or an edge j → i); with loss, one more block per lossy edge coupled
    with the tops of its two ends. A stand-in for the solver's own decomposition (which also merges cliques)."""
    N = dims.nodes
    neighbours: list[set[int]] = [set() for _ in range(2 * N)]

    def couple(a: int, b: int) -> None:
        neighbours[a].add(b)
        neighbours[b].add(a)

    for i in range(N):
        couple(N + i, i)
    for source, target in dims.edges:
        couple(N + target, source)
    if lossy:
        for source, target in dims.edges[: dims.lossy_edges]:  # the count matters, not which edges
            neighbours.append(set())
            couple(len(neighbours) - 1, source)
            couple(len(neighbours) - 1, target)
    remaining = set(range(len(neighbours)))
    cliques: list[set[int]] = []
    while remaining:
        v = min(remaining, key=lambda u: (len(neighbours[u]), u))
        clique = {v} | neighbours[v]
        if not any(clique <= kept for kept in cliques):
            cliques.append(clique)
        for a in neighbours[v]:
            neighbours[a] |= neighbours[v] - {a}
            neighbours[a].discard(v)
        remaining.discard(v)
    return [len(clique) for clique in cliques]


def _kkt(sides) -> float:
    """Σ s(k)² over cones of sides k: the entries of their dense blocks in the interior-point KKT system."""
    return float(sum(_s(k) ** 2 for k in sides))


DENSE_METRIC_UP_TO = 4000  # θ up to which the descent keeps a dense BFGS inverse Hessian (θ² floats); L-BFGS above
DENSE_COPIES = 5  # θ×θ matrices a dense BFGS step holds at once (measured: 425 MB at θ = 3164)
LBFGS_VECTORS = 20  # the floats per gain an L-BFGS memory keeps, about
DESCENT_TYPICAL_EVALUATIONS = 300  # evaluations of a typical MSE descent (its budget is 10⁴: the estimate is rough)
POLISH_TYPICAL_EVALUATIONS = 200  # 8 rounds of at most 25 BFGS iterations, most ending early
BLUE_MATRICES = 10  # m×m matrices the blue start's covariance recursion keeps
BLUE_TYPICAL_ITERATIONS = 100  # steps of its recursion (50–130 measured on relative-measurement rings and chains)
# Seconds per flop of dense BLAS-3 work on one core, and the flops of the dense steps (the fits above were made at
# sizes where the per-call overheads dominate, so the Schur forms and products of the large sizes are counted):
# one step of the blue start's recursion is about 4·(in-degree + 1)·n·m² flops; one evaluation of the MSE descent
# (one real Schur form and a dozen m×m products) about 60·m³. Measured (benchmarks/big_plants_benchmark.py, one
# BLAS thread): the recursion about 0.07 s a step and the descent 1.6 s an evaluation at m = 800 (20 × 40).
MARKOV_TUPLE_COPIES, MARKOV_MAP_COPIES = 4, 2  # the Markov descent's basis tuples and u×u matrices (module docstring)
MARKOV_SECONDS_PER_SQUARE = 3e-7  # its seconds per evaluation per unknown²
SECONDS_PER_FLOP = 5e-11
DESCENT_FLOPS_PER_CUBE = 60
BLUE_SECONDS_PER_FLOP = 2.5e-10  # its products are n × n by n × m blocks, far from BLAS-3's peak

# Work that is not a ladder program but costs like one (keys of :func:`estimate` besides the programs).
VERIFICATION, BLUE_START, OPEN_LOOP = "verification", "blue_start", "open_loop"
DENSE = ("min_variance_descent", "polish", VERIFICATION, BLUE_START, OPEN_LOOP)


def sizes(problem: Problem | Dimensions, program: str) -> Sizes:
    """The compiled SDP of ``program`` (a :class:`~dse_engine.synthesis.ladder.Program` or a key of :data:`DENSE`)
    and its size metric: Σ s(k)² over its small cones and the cliques of its big LMI (:func:`lmi_cliques`); for
    dense work, the floats it keeps (``variables`` is then θ for the searches over the gains, m = N·n for the rest).
    """
    dims = problem if isinstance(problem, Dimensions) else Dimensions.of(problem)
    n, m = dims.states, dims.stacked
    if program in DENSE:
        theta = dims.gains
        if program in (VERIFICATION, OPEN_LOOP):  # the open-loop start is its verification
            return Sizes(m, metric=6.0 * m * m)
        if program == BLUE_START:
            return Sizes(m, metric=float(BLUE_MATRICES * m * m))
        if program == "polish":  # scipy's BFGS: a dense inverse Hessian at any θ; eig's m×m work
            return Sizes(theta, metric=float(6 * m * m + DENSE_COPIES * theta * theta))
        # the MSE descent: its Stein pairs and workspace, and BFGS's dense inverse Hessian with its update's
        # temporaries (about DENSE_COPIES θ×θ) up to DENSE_METRIC_UP_TO gains, an L-BFGS memory above
        dense = theta <= DENSE_METRIC_UP_TO
        metric_floats = DENSE_COPIES * theta * theta if dense else LBFGS_VECTORS * theta
        return Sizes(theta, metric=float(10 * m * m + metric_floats))
    sdp = SDP_OF[str(program)]
    compiled = sdp_sizes(dims, sdp)
    if sdp == MARKOV:
        dense = (2**dims.bursty_edges + 1) * _s(m)
        return replace(compiled, metric=float(dense * dense))
    if sdp == FULL_Q or sdp in (FACTOR_WIDTH_SDP, FACTOR_WIDTH_MIN_VARIANCE_SDP):
        metric = _kkt(compiled.cone_sides)
    else:
        big = 2 if dims.lossy_edges else 1
        metric = _kkt(compiled.cone_sides[big:]) + _kkt(k * n for k in lmi_cliques(dims))
        if dims.lossy_edges:
            metric += _kkt(k * n for k in lmi_cliques(dims, lossy=True))
    return Sizes(compiled.variables, compiled.cone_sides, compiled.equalities, metric)


# The model of each program: which fitted constants estimate it.
MODEL_OF = {
    **{program: "block_lmi" for program, sdp in SDP_OF.items() if sdp in (FEASIBLE, MARGIN, MIN_VARIANCE_SDP)},
    "factor_width": "factor_width",
    "factor_width_min_variance": "factor_width",
    "lmi_start": "full_q",
    "ccl": "full_q",
    "markov_program": "markov",
    "min_variance_descent": "descent",
    "polish": "polish",
    VERIFICATION: "verification",
    OPEN_LOOP: "verification",
    BLUE_START: "blue_start",
}

# Fitted by `OPENBLAS_NUM_THREADS=1 python benchmarks/footprint_benchmark.py --fit` on 2 busy cores (its rows and the
# fit in benchmarks/results/footprint.json; `--refit` fits the recorded rows again): peak RSS of the whole process
# = base_mb + mb_per_metric·metric; one solve (one evaluation of a search over the gains) takes
# seconds_scale·metric^seconds_power seconds.
MODELS: dict[str, dict[str, float]] = {
    "block_lmi": {"base_mb": 156, "mb_per_metric": 5.31e-05, "seconds_scale": 6.95e-05, "seconds_power": 0.813},
    # the time fitted by hand to 8 modes at N·n_x = 6 (0.5 s), 16 and 32 at 8 (6 s, 25 s), 8 at 12 (5 s) and 64 at
    # 10 (490 s), one solve each on 2 cores; the memory not measured: the block LMIs' base and twice the V² floats
    "markov": {"base_mb": 156, "mb_per_metric": 2 * FLOAT / MB, "seconds_scale": 5.1e-7, "seconds_power": 1.25},
    "factor_width": {"base_mb": 162, "mb_per_metric": 5.49e-05, "seconds_scale": 0.000712, "seconds_power": 0.637},
    "full_q": {"base_mb": 153, "mb_per_metric": 4.47e-05, "seconds_scale": 2.29e-05, "seconds_power": 0.779},
    "descent": {"base_mb": 114, "mb_per_metric": 6.22e-06, "seconds_scale": 1.4e-05, "seconds_power": 0.509},
    "polish": {"base_mb": 101, "mb_per_metric": 7.75e-06, "seconds_scale": 4.78e-06, "seconds_power": 0.563},
    "verification": {"base_mb": 102, "mb_per_metric": 1.61e-05, "seconds_scale": 0.00362, "seconds_power": 0.362},
    # 10 m×m matrices; its time is the dense work of its steps (_dense_seconds)
    "blue_start": {"base_mb": 150.0, "mb_per_metric": FLOAT / MB, "seconds_scale": 0.0, "seconds_power": 1.0},
}


def _solves(dims: Dimensions, program: str, problem: Problem | None, settings: Mapping[str, Any]) -> float:
    """How many solves (evaluations, iterations) a rung of ``program`` typically makes."""
    d = dims.stacked
    if program in ("rate_descent", "bisection"):
        return 4 if d >= 100 else 8  # ladder.bisection_bracket's steps
    if program == "continuation":
        return 4
    if program == "factor_width" and problem is not None and problem.options.objective == "fastest":
        return 12  # ladder.FACTOR_WIDTH_SOLVES
    if program == "ccl":
        return 10 if problem is None else min(10, problem.options.max_iterations)
    if program == "min_variance_descent":
        return min(DESCENT_TYPICAL_EVALUATIONS, settings.get("evaluations", DESCENT_TYPICAL_EVALUATIONS))
    if program == "polish":
        return POLISH_TYPICAL_EVALUATIONS
    if program == BLUE_START:
        return BLUE_TYPICAL_ITERATIONS
    return 1


def _dense_seconds(dims: Dimensions, program: str) -> float:
    """The dense BLAS-3 work of one step of the blue start or one evaluation of the descent, in seconds."""
    m = dims.stacked
    if program == BLUE_START:
        in_degree = len(dims.edges) / max(dims.nodes, 1)
        return BLUE_SECONDS_PER_FLOP * 4 * (in_degree + 1) * dims.states * m * m
    if program == "min_variance_descent":
        return SECONDS_PER_FLOP * DESCENT_FLOPS_PER_CUBE * m**3
    return 0.0


def _model(key: str, metric: float) -> Footprint:
    constants = MODELS[key]
    memory = constants["base_mb"] + constants["mb_per_metric"] * metric
    return Footprint(memory, constants["seconds_scale"] * max(metric, 1.0) ** constants["seconds_power"])


def estimate(problem: Problem | Dimensions, program: str, settings: Mapping[str, Any] | None = None) -> Footprint:
    """The estimated peak memory of a rung of ``program`` on ``problem`` and its rough time: its solves (or
    evaluations; the rung's ``settings`` may bound them) and, after each solve of an SDP, the verification of the
    gains it gives."""
    settings = settings or {}
    if "markov_unknowns" in settings:
        return _markov_descent(settings)
    dims = problem if isinstance(problem, Dimensions) else Dimensions.of(problem)
    full = None if isinstance(problem, Dimensions) else problem
    one = _model(MODEL_OF[str(program)], sizes(dims, program).metric)
    count = _solves(dims, str(program), full, settings)
    if str(program) in DENSE:
        return Footprint(one.memory_mb, (one.seconds + _dense_seconds(dims, str(program))) * count)
    check = _model(VERIFICATION, sizes(dims, VERIFICATION).metric)
    return Footprint(max(one.memory_mb, check.memory_mb), (one.seconds + check.seconds) * count)


def _markov_descent(settings: Mapping[str, Any]) -> Footprint:
    """The descent on the exact Markov MSE: the formed map's floats, and its evaluations (module docstring)."""
    unknowns, floats = settings["markov_unknowns"], settings["markov_tuple_floats"]
    memory = (
        MODELS["descent"]["base_mb"]
        + (MARKOV_TUPLE_COPIES * unknowns * floats + MARKOV_MAP_COPIES * unknowns**2) * FLOAT / MB
    )
    evaluations = min(DESCENT_TYPICAL_EVALUATIONS, settings["evaluations"])
    return Footprint(memory, MARKOV_SECONDS_PER_SQUARE * unknowns**2 * evaluations)


def _round(seconds: float) -> float:
    return round(seconds, 1) if seconds < 10 else float(round(seconds))


def _memory(mb: float) -> str:
    return f"{mb / 1024:.1f} GB" if mb >= 1024 else f"{mb:.0f} MB"


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.2g} s" if seconds < 10 else f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def format_memory(mb: float) -> str:
    """``mb`` for a message: "850 MB", "9.1 GB"."""
    return _memory(mb)
