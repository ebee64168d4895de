"""The network as it really runs: noise, lost messages and Monte Carlo runs.

With process noise w ~ (0, Σ_w) and measurement noise v_i ~ (0, Σ_i) (see
:mod:`dse_engine.model.noise`) the stacked error of eq. (error_dynamics) obeys
e(t+1) = S e(t) + (1⊗I) w(t) + blkdiag(L_i) v(t).

Lost messages. A message on edge j → i is lost with probability p, independently
per edge and step. The receiver then uses its own estimate x̂_i in place of x̂_j
in every term of eq. (observer): A ϖ_ij x̂_j becomes A ϖ_ij x̂_i and
M_ij (x̂_j − x̂_i) becomes 0. In error coordinates e_j → e_i for that edge, so with
K_ij = ϖ_ij A + M_ij, the coefficient of e_j in row i of S,

    e_i(t+1) = [S e(t)]_i + Σ_{j→i lost at t} K_ij (e_i(t) − e_j(t)) + w(t) + L_i v_i(t).

(When every message is lost node i runs open loop, e_i⁺ = (A + L_i C_i) e_i, as
the rows of W sum to 1.) The recursion is simulated for all runs at once; the
plant state, which grows like 10^t on the paper's example, never enters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field
from scipy.linalg import block_diag

from dse_engine.checks.delays import DelayFigures, delay_figures
from dse_engine.checks.evaluation import EXACT_LOSSY_STATES, NOT_MEAN_SQUARE_STABLE, Evaluation, evaluate
from dse_engine.checks.fourth_moment import fourth_moment
from dse_engine.checks.random_delays import RandomDelayFigures, random_delay_figures
from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.gains import Gains, GainsLike, as_gains, error_matrix
from dse_engine.model.link_delays import DelayLaw, delay_laws, fixed_delays
from dse_engine.model.loss_model import EdgeChains, edge_chains
from dse_engine.model.matrices import Matrix
from dse_engine.model.noise import Noise, NoiseSpec
from dse_engine.model.options import LINK_LOSS_FORMS, RANDOM_DELAY_FORM, DelaySpec, LinkLossSpec
from dse_engine.model.problem import Problem
from dse_engine.simulation.delayed import DelayedRecursion, RandomDelayRecursion
from dse_engine.simulation.deterministic import MAX_STEPS, _initial_states, _input_sequence
from dse_engine.simulation.draws import Draws
from dse_engine.simulation.montecarlo import Statistics, divergence_threshold, monte_carlo


@dataclass(frozen=True)
class StochasticLimits:
    """Bounds on a stochastic request; the service sets its own."""

    max_steps: int = MAX_STEPS  # the limit of a noise-free simulation too
    max_runs: int = 10_000
    # runs × steps × N·n_x: 100 runs × 10⁴ steps of G_b is 2.5·10⁷ and takes well under a second.
    max_work: int = 500_000_000


class MonteCarloOptions(BaseModel):
    """Noise, lost messages and Monte Carlo runs: the fields every stochastic request (a comparison too) adds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    noise: NoiseSpec | None = Field(
        None, description="Process and measurement covariances, as options.noise; default: the design's own."
    )
    link_loss: LinkLossSpec = Field(
        0.0,
        description=(
            "Probability p ∈ [0, 1) that a message is lost in a step, independently per edge and step; or"
            " {'<source>-><target>': p} per edge (edges not listed lose nothing)." + LINK_LOSS_FORMS
        ),
    )
    runs: int = Field(1, description="Monte Carlo runs.")
    seed: int = Field(0, description="Seed of every random draw: the same request gives the same numbers.")


class StochasticOptions(MonteCarloOptions):
    """A stochastic simulation's fields: those of :class:`MonteCarloOptions` and late messages (the baselines
    of a comparison have no timing for them)."""

    link_delay: DelaySpec = Field(
        0,
        description=(
            "Steps d ≥ 0 by which every edge delivers its messages late, or {'<source>-><target>': d} per edge"
            " (edges not listed: 0): node i uses A^d x̂_j(t − d) in place of x̂_j(t), as options.link_delay. The"
            " exact steady-state MSE is then that of the delayed error system. Not with link_loss." + RANDOM_DELAY_FORM
        ),
    )


@dataclass(frozen=True, eq=False)
class Setup:
    """A checked stochastic request in numeric form."""

    steps: int
    runs: int
    seed: int
    noise: Noise | None
    chains: EdgeChains  # the loss chain of each edge of problem.edges
    delays: tuple[int, ...] | None = None  # steps late per edge of problem.edges; None when no edge is late
    delay_laws: tuple[DelayLaw, ...] | None = None  # per edge, when some delay is random (then delays is None)

    @property
    def late(self) -> bool:
        """Whether some message arrives late, by fixed or random delays."""
        return self.delays is not None or self.delay_laws is not None

    @property
    def loss(self) -> Matrix:
        """(E,): each edge's (mean) loss probability."""
        return self.chains.mean_loss

    def draws(self, width: int) -> Draws:
        return Draws(self.noise, self.chains, self.runs, self.steps, self.seed, width)


def prepare(
    problem: Problem,
    options: MonteCarloOptions,
    steps: int,
    *,
    limits: StochasticLimits | None = None,
    errors: list[FieldError] | None = None,
) -> Setup:
    """Check ``options`` and ``steps`` against ``problem`` and ``limits``.

    Raises
    ------
    ProblemError
        With every violation (and those already in ``errors``), each naming its field:
        ``steps``, ``runs``, ``seed``, ``noise.process``, ``noise.measurement.<id>``,
        ``link_loss`` or ``link_loss['<source>-><target>']``.
    """
    limits = limits or StochasticLimits()
    errors = list(errors or [])
    if not 0 <= steps <= limits.max_steps:
        errors.append(FieldError("steps", f"steps must be between 0 and {limits.max_steps}, got {steps}"))
    if not 1 <= options.runs <= limits.max_runs:
        errors.append(FieldError("runs", f"runs must be between 1 and {limits.max_runs}, got {options.runs}"))
    else:
        work = options.runs * steps * problem.stacked_states
        if work > limits.max_work:
            errors.append(
                FieldError(
                    "runs",
                    f"runs × steps × N·n_x = {work:.3g} exceeds the limit of {limits.max_work:.3g}; ask for fewer"
                    " runs or steps",
                )
            )
    if options.seed < 0:
        errors.append(FieldError("seed", f"seed must be ≥ 0, got {options.seed}"))
    noise = problem.noise
    if options.noise is not None:
        noise = problem.noise_of(options.noise, errors, field="noise")
    chains = edge_chains(options.link_loss, problem.node_ids, problem.edges, errors, "link_loss")
    laws = delay_laws(getattr(options, "link_delay", 0), problem.node_ids, problem.edges, errors, "link_delay")
    late = any(len(law) > 1 for law in laws)
    if late and np.any(chains.mean_loss > 0):
        errors.append(FieldError("link_delay", "link_delay cannot be combined with link_loss in a simulation"))
    if errors:
        raise ProblemError(errors)
    delays = fixed_delays(laws) if late else None
    random = laws if late and delays is None else None
    return Setup(
        steps=steps, runs=options.runs, seed=options.seed, noise=noise, chains=chains, delays=delays, delay_laws=random
    )


TRUST_STANDARD_ERRORS = 4.0  # a Monte Carlo mean further than this from the exact value is not to be trusted
TRUST_MIN_RUNS = 10  # below, the standard error is itself too rough to judge the mean by
UNSTABLE = NOT_MEAN_SQUARE_STABLE


class LinearErrorSystem:
    """e(t+1) = Φ e(t) + G_w w(t) + G_v v(t), minus the terms of lost messages, for all runs at once.

    ``blocks`` estimates of size n are stacked in e. A lost message on edge k
    (source j, target i) adds K_k (e_i − e_j) to block i, where K_k is the
    coefficient of e_j in block row i of Φ.
    """

    def __init__(
        self,
        phi: Matrix,
        process_gain: Matrix,
        measurement_gain: Matrix,
        n: int,
        edges: tuple[tuple[int, int], ...] = (),
    ):
        self.phi_t = phi.T.copy()
        self.process_t, self.measurement_t = process_gain.T.copy(), measurement_gain.T.copy()
        self.n, self.blocks = n, phi.shape[0] // n
        E, d = len(edges), phi.shape[0]
        # difference[k] = K_k (e_j − e_i) stacked over edges; scatter adds block k to its target's rows.
        self.difference_t = np.zeros((d, E * n))
        self.scatter_t = np.zeros((E * n, d))
        for k, (j, i) in enumerate(edges):
            coupling = phi[i * n : (i + 1) * n, j * n : (j + 1) * n]
            rows = slice(k * n, (k + 1) * n)
            self.difference_t[j * n : (j + 1) * n, rows] += coupling.T
            self.difference_t[i * n : (i + 1) * n, rows] -= coupling.T
            self.scatter_t[rows, i * n : (i + 1) * n] = np.eye(n)
        self.both = np.hstack([self.phi_t, self.difference_t])  # one product gives Φe and every K_k (e_j − e_i)

    def advance(
        self, e: Matrix, length: int, w: Matrix | None, v: Matrix | None, lost: np.ndarray | None
    ) -> tuple[Matrix, Matrix]:
        runs = e.shape[0]
        if not self.scatter_t.size:  # no messages (centralised, local filters): nothing to lose
            lost = None
        injected = None
        if w is not None:
            injected = w @ self.process_t
        if v is not None and self.measurement_t.size:
            from_v = v @ self.measurement_t
            injected = from_v if injected is None else injected + from_v
        d = e.shape[1]
        trajectory = np.empty((length, runs, d))
        for k in range(length):
            if lost is None:
                following = np.matmul(e, self.phi_t, out=trajectory[k])
            else:
                product = e @ self.both
                differences = product[:, d:].reshape(runs, -1, self.n) * lost[k][:, :, None]  # lost edges only
                following = np.subtract(
                    product[:, :d], differences.reshape(runs, -1) @ self.scatter_t, out=trajectory[k]
                )
            if injected is not None:
                following += injected[k]
            e = following
        e = e.copy()  # not a view into this chunk's buffer
        blocks = trajectory.reshape(length, runs, self.blocks, self.n)
        squared = np.einsum("trbk,trbk->trb", blocks, blocks)
        return e, squared


def design_system(problem: Problem, gains: Gains) -> LinearErrorSystem:
    """The error system of the distributed observer with ``gains``."""
    n, N = problem.n_states, problem.n_nodes
    return LinearErrorSystem(
        error_matrix(problem, gains), np.tile(np.eye(n), (N, 1)), block_diag(*gains.L), n, problem.edges
    )


def exact_steady_state_mse(problem: Problem, gains: GainsLike | Evaluation, noise: Noise | None) -> Matrix | None:
    """tr of node i's block of Σ = S Σ Sᵀ + V (:meth:`Evaluation.node_mse`): the stationary E‖x − x̂_i‖² without
    lost messages under ``noise`` (None: problem.noise; zero without any); None when ρ(S) ≥ 1."""
    return evaluate(problem, gains).node_mse(noise)


def noise_scale(noise: Noise | None) -> float:
    if noise is None:
        return 0.0
    return float(np.sqrt(np.trace(noise.process) + np.trace(noise.stacked_measurement())))


Series = dict[str, list[float | None]]


def _series(values: Matrix, ids: tuple[str, ...]) -> Series:
    columns = values.T.tolist()
    if np.isnan(values).any():
        columns = [[None if x != x else x for x in column] for column in columns]  # x != x: NaN
    return dict(zip(ids, columns, strict=True))


def _per_node(values: Matrix | None, ids: tuple[str, ...]) -> dict[str, float | None]:
    return {node_id: None if values is None else float(values[i]) for i, node_id in enumerate(ids)}


class StochasticResult(BaseModel):
    """The answer of a stochastic simulation; ``model_dump(mode="json")`` is the response body."""

    model_config = ConfigDict(frozen=True)

    steps: int
    error_norms: Series = Field(description="‖x(t) − x̂_i(t)‖ of run 0, t = 0..T.")
    precision_note: str | None = Field(None, description="Set when the errors diverged; values after are null.")
    rmse: Series = Field(description="sqrt of the mean over runs of ‖x(t) − x̂_i(t)‖², t = 0..T.")
    rmse_p05: Series = Field(description="5th percentile over runs of ‖x(t) − x̂_i(t)‖.")
    rmse_p95: Series = Field(description="95th percentile over runs of ‖x(t) − x̂_i(t)‖.")
    steady_state_mse: dict[str, float | None] = Field(
        description="Mean over runs and over t = ⌈T/2⌉..T of ‖x(t) − x̂_i(t)‖²; null if diverged."
    )
    exact_steady_state_mse: dict[str, float | None] = Field(
        description="Stationary E‖x − x̂_i‖² without lost messages (discrete Lyapunov equation); null if ρ(S) ≥ 1."
        " With link_delay, that of the delayed error system; null if it is not stable."
    )
    realised_loss_rate: float | None = Field(description="Lost messages over messages sent; null without edges.")
    steady_state_stderr: dict[str, float | None] = Field(
        description="Standard error of steady_state_mse from the spread of the per-run means; null with one run."
    )
    exact_lossy_steady_state_mse: dict[str, float | None] | None = Field(
        None,
        description="Stationary E‖x − x̂_i‖² with the request's link_loss (exact second moment, N·n_x ≤"
        f" {EXACT_LOSSY_STATES}; for bursty loss that of the Markov jump system, dse_engine.checks.markov_loss);"
        " exact_steady_state_mse without loss; null if not mean-square stable or not computed (trust_note says"
        " why).",
    )
    trust_note: str | None = Field(
        None,
        description="Why steady_state_mse is not to be trusted as an estimate of the exact value: an unbounded"
        " fourth moment (its variance is infinite) or a gap beyond"
        f" {TRUST_STANDARD_ERRORS:g} standard errors; null when neither is found.",
    )
    diverged_at: int | None = Field(None, exclude=True)


def statistics_fields(stats: Statistics, ids: tuple[str, ...]) -> dict:
    return {
        "rmse": _series(stats.rmse, ids),
        "rmse_p05": _series(stats.low, ids),
        "rmse_p95": _series(stats.high, ids),
        "steady_state_mse": _per_node(stats.steady_state_mse, ids),
        "steady_state_stderr": _per_node(stats.steady_state_stderr, ids),
        "diverged_at": stats.diverged_at,
    }


def divergence_note(stats: Statistics, threshold: float) -> str | None:
    if stats.diverged_at is None:
        return None
    return (
        f"The errors diverged: some run's ‖x − x̂_i‖ passed {threshold:.3g} (or overflowed) at step"
        f" {stats.diverged_at}; values from that step on are null."
    )


def initial_states(
    problem: Problem, runs: int, seed: int, x0: ArrayLike | None, xhat0: ArrayLike | None
) -> tuple[Matrix, Matrix, list[FieldError]]:
    """x(0), shaped (runs, n), and x̂_i(0), shaped (runs, N, n), with the violations of x0 and xhat0.

    As in :func:`dse_engine.simulation.deterministic.simulate`: given states are used in every run;
    missing ones are drawn from N(0, I) with ``seed``, so that run 0 starts where
    ``simulate(..., seed=seed)`` does.
    """
    errors: list[FieldError] = []
    n, N = problem.n_states, problem.n_nodes
    x, x_hat = _initial_states(problem, x0, xhat0, seed, errors)
    if errors:
        return np.zeros((runs, n)), np.zeros((runs, N, n)), errors
    rng = np.random.default_rng(seed)
    xs = np.tile(x, (runs, 1)) if x0 is not None else rng.standard_normal((runs, n))
    x_hats = np.tile(x_hat, (runs, 1, 1)) if xhat0 is not None else rng.standard_normal((runs, N, n))
    return xs, x_hats, errors


def initial_errors(
    problem: Problem, runs: int, seed: int, x0: ArrayLike | None, xhat0: ArrayLike | None
) -> tuple[Matrix, list[FieldError]]:
    """e(0) = x(0) − x̂_i(0) for every run, shaped (runs, N·n); see :func:`initial_states`."""
    xs, x_hats, errors = initial_states(problem, runs, seed, x0, xhat0)
    return (xs[:, None, :] - x_hats).reshape(runs, -1), errors


def _lossy_exact(
    problem: Problem, evaluation: Evaluation, setup: Setup, exact: Matrix | None
) -> tuple[Matrix | None, str | None]:
    """The stationary E‖x − x̂_i‖² per node with the request's loss probabilities, or None and why not.

    Up to EXACT_LOSSY_STATES, routed by size as every exact lossy MSE (:meth:`Evaluation.lossy_mse`).
    """
    if not np.any(setup.loss > 0):
        return exact, None if exact is not None else "ρ(S) ≥ 1"
    size = problem.stacked_states
    if size > EXACT_LOSSY_STATES:
        return None, f"N·n_x = {size} exceeds {EXACT_LOSSY_STATES}, the size of a simulation's exact lossy MSE"
    return evaluation.lossy_mse(setup.chains, setup.noise)


def trust_note(
    problem: Problem, gains: Gains, setup: Setup, stats: Statistics, exact: Matrix | None, reason: str | None
) -> str | None:
    """Why the Monte Carlo steady_state_mse is not to be trusted, or None.

    ``exact`` is the stationary MSE with the request's loss (``reason`` why it is missing). Two findings:
    E‖e‖⁴ unbounded (:func:`~dse_engine.checks.fourth_moment.fourth_moment`: the mean then has infinite
    variance and its standard error measures nothing), and, with at least TRUST_MIN_RUNS runs, a node
    whose mean lies more than TRUST_STANDARD_ERRORS standard errors from the exact value.
    """
    if stats.steady_state_mse is None:  # diverged: precision_note says where, there is no mean to judge
        return None
    if reason == UNSTABLE:
        return f"{UNSTABLE[0].upper()}{UNSTABLE[1:]}: steady_state_mse estimates no stationary value."
    notes = []
    if np.any(setup.loss > 0):
        moment = fourth_moment(problem, gains, setup.chains)
        if moment.bounded is False:
            notes.append(
                f"{moment.note}, so steady_state_mse has infinite variance and its standard error does not bound"
                " its error"
            )
    stderr = stats.steady_state_stderr
    if exact is not None and stderr is not None and setup.runs >= TRUST_MIN_RUNS:
        with np.errstate(divide="ignore", invalid="ignore"):
            gaps = np.abs(stats.steady_state_mse - exact) / stderr
        far = [
            (node_id, gap) for node_id, gap in zip(problem.node_ids, gaps, strict=True) if gap > TRUST_STANDARD_ERRORS
        ]
        if far:
            listed = ", ".join(f"'{node_id}' ({gap:.3g})" for node_id, gap in far)
            notes.append(
                f"the Monte Carlo mean steady_state_mse is more than {TRUST_STANDARD_ERRORS:g} standard errors"
                f" from the exact value at node(s) {listed}: too few runs or steps (the mean starts at step"
                f" {stats.window_start}), or heavy tails"
            )
    if not notes:
        return None
    exact_name = "exact_lossy_steady_state_mse" if np.any(setup.loss > 0) else "exact_steady_state_mse"
    text = "; ".join(notes)
    return f"{text[0].upper()}{text[1:]}." + (f" Trust {exact_name}." if exact is not None else "")


def simulate_stochastic(
    problem: Problem,
    gains: GainsLike,
    steps: int,
    options: StochasticOptions | None = None,
    *,
    x0: ArrayLike | None = None,
    xhat0: ArrayLike | None = None,
    inputs: ArrayLike | None = None,
    limits: StochasticLimits | None = None,
) -> StochasticResult:
    """Monte Carlo simulation of the distributed observer under noise and lost messages.

    ``x0``, ``xhat0`` and ``inputs`` are as in :func:`dse_engine.simulation.deterministic.simulate`;
    the errors do not depend on the inputs, which are only checked. Without noise
    and with ``link_loss`` 0 every run is that noise-free simulation.

    Raises
    ------
    ProblemError
        Naming each bad field (see :func:`prepare`, and ``x0``, ``xhat0``, ``input``).
    """
    gains = as_gains(problem, gains)
    options = options or StochasticOptions()
    bounds = limits or StochasticLimits()
    runs = options.runs if 1 <= options.runs <= bounds.max_runs else 1
    e0, errors = initial_errors(problem, runs, max(options.seed, 0), x0, xhat0)
    if inputs is not None:
        _input_sequence(problem, inputs, steps if 0 <= steps <= bounds.max_steps else 0, errors)
    setup = prepare(problem, options, steps, limits=limits, errors=errors)
    if setup.late:
        return _simulate_late_messages(problem, gains, setup, e0)
    evaluation = Evaluation(problem, gains)
    system = design_system(problem, gains)
    blocks = e0.reshape(setup.runs, problem.n_nodes, problem.n_states)
    squared0 = np.einsum("rbk,rbk->rb", blocks, blocks)
    exact = evaluation.node_mse(setup.noise)
    threshold = divergence_threshold(squared0, noise_scale(setup.noise), None if exact is None else exact.max())
    draws = setup.draws(problem.stacked_states + problem.n_states + len(problem.edges))
    stats = monte_carlo(system.advance, e0, squared0, draws, threshold)
    ids = problem.node_ids
    # model_construct: the engine's own numbers need no validation (it costs ~0.2 s for 10⁴ steps).
    lossy, reason = _lossy_exact(problem, evaluation, setup, exact)
    note = divergence_note(stats, threshold)
    if note is None and reason == UNSTABLE:
        note = (
            "With these loss probabilities the errors are not mean-square stable: E‖x − x̂_i‖² grows without"
            " bound, so steady_state_mse is the mean over the last half of this horizon, not a stationary value."
        )
    return StochasticResult.model_construct(
        steps=steps,
        error_norms=_series(stats.first_run, ids),
        precision_note=note,
        exact_steady_state_mse=_per_node(exact, ids),
        exact_lossy_steady_state_mse=_per_node(lossy, ids),
        trust_note=trust_note(problem, gains, setup, stats, lossy, reason),
        realised_loss_rate=draws.realised_loss_rate(),
        **statistics_fields(stats, ids),
    )


def _simulate_late_messages(problem: Problem, gains: Gains, setup: Setup, e0: Matrix) -> StochasticResult:
    """The Monte Carlo runs with late messages (:mod:`dse_engine.simulation.delayed`), against the delayed error
    system's exact MSE (:func:`~dse_engine.checks.delays.delay_figures`, or with random delays
    :func:`~dse_engine.checks.random_delays.random_delay_figures`)."""
    figures: DelayFigures | RandomDelayFigures
    if setup.delay_laws is not None:
        # the delays' own stream: the draws take the first three children of the seed
        delays_seed = np.random.SeedSequence(setup.seed).spawn(4)[3]
        recursion = RandomDelayRecursion(problem, gains, setup.delay_laws, seed=delays_seed)
        figures = random_delay_figures(problem, gains, setup.delay_laws, setup.noise)
    else:
        recursion = DelayedRecursion(problem, gains, setup.delays)
        figures = delay_figures(problem, gains, setup.delays, setup.noise)
    blocks = e0.reshape(setup.runs, problem.n_nodes, problem.n_states)
    squared0 = np.einsum("rbk,rbk->rb", blocks, blocks)
    exact = None if figures.node_mse is None else np.array(figures.node_mse)
    if exact is None and figures.stable and setup.noise is None:
        exact = np.zeros(problem.n_nodes)  # stable without noise: the errors vanish
    threshold = divergence_threshold(squared0, noise_scale(setup.noise), None if exact is None else exact.max())
    draws = setup.draws(recursion.states)
    stats = monte_carlo(recursion.advance, recursion.start(e0), squared0, draws, threshold)
    ids = problem.node_ids
    note = divergence_note(stats, threshold)
    reason = None if exact is not None else figures.note
    if note is None and not figures.stable:
        unstable = (
            f"not proven mean-square stable ({figures.note})"
            if setup.delay_laws is not None
            else "not stable (ρ of the delayed error system ≥ 1)"
        )
        note = (
            f"With these delays the errors are {unstable}, so steady_state_mse is the mean over the last half of"
            " this horizon, not a stationary value."
        )
    return StochasticResult.model_construct(
        steps=setup.steps,
        error_norms=_series(stats.first_run, ids),
        precision_note=note,
        exact_steady_state_mse=_per_node(exact, ids),
        exact_lossy_steady_state_mse=None,
        trust_note=trust_note(problem, gains, setup, stats, exact, reason),
        realised_loss_rate=draws.realised_loss_rate(),
        **statistics_fields(stats, ids),
    )
