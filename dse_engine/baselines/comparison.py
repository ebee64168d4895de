"""The distributed observer against the estimators engineers know, on identical random draws.

Every estimator is fed the same w(t), v(t) and the same lost messages (see
:mod:`dse_engine.simulation.draws`) and starts from the same point: x(0) ~ N(0, I) drawn from
the seed, every estimate 0, so that P(0) = I is the true initial covariance of
the Kalman-type filters.

- ``design`` and ``design:<id>``: distributed observers with given gains (eq. (observer)).
- ``centralized_kalman``: the steady-state one-step predictor with every measurement at one
  place (:mod:`dse_engine.checks.kalman`), the floor. Its one estimate is reported under every node.
- ``local_kalman``: each node's own steady-state predictor from (C_i, A, Σ_w, Σ_i), at the
  nodes where that pair is detectable; the others are named in the message.
- ``kalman_consensus``: Olfati-Saber's Kalman consensus filter over the same graph (:mod:`dse_engine.baselines.kcf`).

The centralised and local filters need no messages, so link_loss does not touch them.

Beside the estimators, ``information_floor`` is the least steady-state MSE at each node of any estimator with
eq. (observer)'s timing (:mod:`dse_engine.checks.information_floor`): an estimator at it can only be beaten by
changing the network or the sensors.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.linalg import block_diag

from dse_engine.baselines.kcf import COVARIANCE_LIMIT, KalmanConsensus, default_consensus_gain
from dse_engine.checks.detectability import is_detectable
from dse_engine.checks.evaluation import EXACT_LOSSY_STATES, Evaluation
from dse_engine.checks.information_floor import InformationFloorError, information_floor_mse
from dse_engine.checks.kalman import KalmanError, steady_state_predictor
from dse_engine.errors import FieldError, ProblemError
from dse_engine.model.gains import Gains, GainsLike, as_gains
from dse_engine.model.matrices import Matrix
from dse_engine.model.problem import Problem
from dse_engine.simulation.montecarlo import Statistics, divergence_threshold, monte_carlo
from dse_engine.simulation.stochastic import (
    LinearErrorSystem,
    MonteCarloOptions,
    Series,
    Setup,
    StochasticLimits,
    design_system,
    noise_scale,
    prepare,
    statistics_fields,
)

BUILT_IN = ("centralized_kalman", "local_kalman", "kalman_consensus")
DESIGN = "design"
DESIGN_PREFIX = "design:"
Status = Literal["ok", "diverged", "not_applicable"]


class ComparisonOptions(MonteCarloOptions):
    """The body of a comparison request."""

    steps: int = Field(1000, description="Steps of every run.")
    estimators: list[str] = Field(
        default_factory=lambda: [DESIGN, *BUILT_IN],
        description="design, centralized_kalman, local_kalman, kalman_consensus or design:<id>.",
    )
    consensus_gain: float | None = Field(
        None,
        description="ε of the Kalman consensus filter, γ_i = ε/(1 + ‖M_i‖_F); default 1/(1 + largest in-degree).",
    )


class EstimatorResult(BaseModel):
    model_config = ConfigDict(frozen=True)

    status: Status
    message: str | None = None
    rmse: Series | None = None
    steady_state_mse: dict[str, float | None] | None = None
    # For plots and tests; not part of the answer.
    rmse_p05: Series | None = Field(None, exclude=True)
    rmse_p95: Series | None = Field(None, exclude=True)
    steady_state_stderr: dict[str, float | None] | None = Field(None, exclude=True)
    exact_steady_state_mse: dict[str, float | None] | None = Field(None, exclude=True)
    diverged_at: int | None = Field(None, exclude=True)


class SummaryRow(BaseModel):
    model_config = ConfigDict(frozen=True)

    estimator: str
    mean_mse: float | None = Field(description="Mean over nodes of the steady-state MSE.")
    worst_mse: float | None = Field(description="Largest steady-state MSE of any node.")
    ratio_to_centralized: float | None = Field(description="mean_mse over centralized_kalman's, when both ran.")
    ratio_to_information_floor: float | None = Field(
        None,
        description=(
            "mean_mse over the information floor's mean, when both exist; near 1, only the network can help."
            " mean_mse is a Monte Carlo estimate, so a design at the floor may show a little below 1."
        ),
    )


class InformationFloor(BaseModel):
    model_config = ConfigDict(frozen=True)

    per_node: dict[str, float] | None = Field(
        None,
        description=(
            "Per node i, tr Cov(x(t) | y_j(τ), τ ≤ t − 1 − d(j, i)), d the hop distance from j to i: the least"
            " steady-state MSE of any estimator with eq. (observer)'s timing, one message per edge per step"
            " computed from measurements up to the step before. Lost messages only remove information, so it"
            " bounds the lossy MSE too. A filter that forwards a measurement in the step it is taken (the Kalman"
            " consensus filter) gains one hop and may go below it."
        ),
    )
    mean: float | None = Field(None, description="Mean over nodes of per_node.")
    message: str | None = Field(None, description="Why the floor is null, when it is.")


class ComparisonResult(BaseModel):
    """``model_dump(mode="json")`` is the response body."""

    model_config = ConfigDict(frozen=True)

    estimators: dict[str, EstimatorResult]
    summary: list[SummaryRow]
    information_floor: InformationFloor
    steps: int = Field(exclude=True)
    consensus_gain: float = Field(exclude=True)
    sample_period: float | None = Field(None, exclude=True)  # h of a continuous-time plant, for the time axis


def _check_names(names: list[str], gain_sets: Mapping[str, Gains], errors: list[FieldError]) -> None:
    seen: set[str] = set()
    for k, name in enumerate(names):
        field = f"estimators[{k}]"
        if name in seen:
            errors.append(FieldError(field, f"{field}: '{name}' is listed twice"))
        seen.add(name)
        if name in BUILT_IN or name in gain_sets:
            continue
        if name == DESIGN or name.startswith(DESIGN_PREFIX):
            errors.append(FieldError(field, f"{field}: no gains were given for '{name}'"))
        else:
            known = ", ".join([DESIGN, *BUILT_IN, DESIGN_PREFIX + "<id>"])
            errors.append(FieldError(field, f"{field}: unknown estimator '{name}'; known: {known}"))


def _finished(
    stats: Statistics, ids: tuple[str, ...], threshold: float, exact: Matrix | None = None
) -> EstimatorResult:
    fields = statistics_fields(stats, ids)
    exact_fields = None if exact is None else dict(zip(ids, map(float, exact), strict=True))
    if stats.diverged_at is not None:
        return EstimatorResult(
            status="diverged",
            message=f"diverged at step {stats.diverged_at}: some run's ‖x − x̂_i‖ passed {threshold:.3g} or overflowed",
            diverged_at=stats.diverged_at,
            exact_steady_state_mse=exact_fields,
        )
    return EstimatorResult.model_construct(  # the engine's own numbers: no validation of 10⁴-long lists
        status="ok",
        message=None,
        rmse=fields["rmse"],
        rmse_p05=fields["rmse_p05"],
        rmse_p95=fields["rmse_p95"],
        steady_state_mse=fields["steady_state_mse"],
        steady_state_stderr=fields["steady_state_stderr"],
        exact_steady_state_mse=exact_fields,
    )


def _squared(e: Matrix, blocks: int) -> Matrix:
    shaped = e.reshape(e.shape[0], blocks, -1)
    return np.einsum("rbk,rbk->rb", shaped, shaped)


def _linear(
    system: LinearErrorSystem, setup: Setup, x0: Matrix, ids: tuple[str, ...], exact: Matrix | None
) -> EstimatorResult:
    e0 = np.tile(x0, (1, system.blocks))
    squared0 = _squared(e0, system.blocks)
    worst = None if exact is None else float(exact.max())
    threshold = divergence_threshold(squared0, noise_scale(setup.noise), worst)
    draws = setup.draws(system.blocks * system.n + x0.shape[1] + setup.loss.size)
    return _finished(monte_carlo(system.advance, e0, squared0, draws, threshold), ids, threshold, exact)


def _design(problem: Problem, gains: Gains, setup: Setup, x0: Matrix) -> EstimatorResult:
    evaluation = Evaluation(problem, gains)
    exact = evaluation.node_mse(setup.noise)
    result = _linear(design_system(problem, gains), setup, x0, problem.node_ids, exact)
    # the exact mean-square test up to the size of a simulation's: ρ(T_p) at the request's loss
    exact_test = np.any(setup.loss > 0) and problem.stacked_states <= EXACT_LOSSY_STATES
    radius = evaluation.loss_radius(setup.chains)[0] if exact_test else None
    if result.status == "ok" and radius is not None and not radius < 1:
        message = "not mean-square stable with these loss probabilities: steady_state_mse is not a stationary value"
        result = result.model_copy(update={"message": message})
    return result


def _centralized(problem: Problem, setup: Setup, x0: Matrix) -> EstimatorResult:
    noise = setup.noise
    try:
        kf = steady_state_predictor(problem.A, np.vstack(problem.C), noise.process, noise.stacked_measurement())
    except KalmanError as error:
        return EstimatorResult(status="not_applicable", message=str(error))
    n = problem.n_states
    system = LinearErrorSystem(problem.A - kf.gain @ np.vstack(problem.C), np.eye(n), -kf.gain, n)
    result = _linear(system, setup, x0, ("centralized",), np.array([kf.mse]))
    if result.status != "ok":
        return result
    # One estimate, shown under every node id so that every estimator answers per node.
    spread = {}
    for key in ("rmse", "rmse_p05", "rmse_p95", "steady_state_mse", "steady_state_stderr", "exact_steady_state_mse"):
        value = getattr(result, key)
        spread[key] = None if value is None else dict.fromkeys(problem.node_ids, value["centralized"])
    return result.model_copy(update={**spread, "message": "one estimate, the same at every node"})


def _local(problem: Problem, setup: Setup, x0: Matrix) -> EstimatorResult:
    noise = setup.noise
    n = problem.n_states
    offsets = np.cumsum([0, *(c.shape[0] for c in problem.C)])
    nodes, closed_loop, gains, reasons = [], [], [], []
    for i, (c, sigma) in enumerate(zip(problem.C, noise.measurement, strict=True)):
        if not is_detectable(problem.A, c, problem.options.detectability_tolerance):
            reasons.append(f"node '{problem.node_ids[i]}': (C_i, A) is not detectable")
            continue
        try:
            kf = steady_state_predictor(problem.A, c, noise.process, sigma)
        except KalmanError as error:
            reasons.append(f"node '{problem.node_ids[i]}': {error}")
            continue
        nodes.append(i)
        closed_loop.append(problem.A - kf.gain @ c)
        gains.append((kf.gain, kf.mse))
    if not nodes:
        return EstimatorResult(status="not_applicable", message="no node can estimate alone; " + "; ".join(reasons))
    measurement_gain = np.zeros((len(nodes) * n, offsets[-1]))
    for k, (i, (gain, _)) in enumerate(zip(nodes, gains, strict=True)):
        measurement_gain[k * n : (k + 1) * n, offsets[i] : offsets[i + 1]] = -gain
    system = LinearErrorSystem(block_diag(*closed_loop), np.tile(np.eye(n), (len(nodes), 1)), measurement_gain, n)
    ids = tuple(problem.node_ids[i] for i in nodes)
    result = _linear(system, setup, x0, ids, np.array([mse for _, mse in gains]))
    if reasons:
        result = result.model_copy(update={"message": "not applicable at " + "; ".join(reasons)})
    return result


def _consensus(problem: Problem, setup: Setup, x0: Matrix, gain: float) -> EstimatorResult:
    noise = setup.noise
    for node_id, c, sigma in zip(problem.node_ids, problem.C, noise.measurement, strict=True):
        if c.shape[0] and np.linalg.eigvalsh(sigma)[0] <= 0:
            return EstimatorResult(
                status="not_applicable",
                message=f"node '{node_id}' has a singular measurement noise covariance; the filter needs Σ_i⁻¹",
            )
    lossy = bool(np.any(setup.loss > 0))
    filter_ = KalmanConsensus(problem, noise, gain, setup.runs, lossy)
    N = problem.n_nodes
    e0 = np.repeat(x0[:, None, :], N, axis=1)
    squared0 = np.einsum("rnk,rnk->rn", e0, e0)
    threshold = divergence_threshold(squared0, noise_scale(noise))
    draws = setup.draws(problem.stacked_states * (problem.n_states + 1))
    stats = monte_carlo(filter_.advance, (e0, filter_.initial_covariance()), squared0, draws, threshold)
    result = _finished(stats, problem.node_ids, threshold)
    if filter_.unbounded_at is not None and stats.diverged_at == filter_.unbounded_at:
        names = ", ".join(f"'{problem.node_ids[i]}'" for i in filter_.unbounded_nodes)
        result = result.model_copy(
            update={
                "message": f"diverged at step {filter_.unbounded_at}: the filter's own covariance P_i passed"
                f" {COVARIANCE_LIMIT:.0e} at node(s) {names}, whose measurements and neighbours' cannot detect"
                " every unstable mode of A, so P_i grows without bound"
            }
        )
    default = default_consensus_gain(problem)
    stated = f"consensus gain ε = {gain:.4g}" + (" (the default, 1/(1 + largest in-degree))" if gain == default else "")
    message = stated if result.message is None else f"{result.message}; {stated}"
    return result.model_copy(update={"message": message})


def _information_floor(problem: Problem, setup: Setup) -> InformationFloor:
    try:
        per_node = information_floor_mse(problem, setup.noise)
    except InformationFloorError as error:
        return InformationFloor(message=str(error))
    return InformationFloor(per_node=per_node, mean=float(np.mean(list(per_node.values()))))


def _summary(results: dict[str, EstimatorResult], information_floor: InformationFloor) -> list[SummaryRow]:
    def mean_and_worst(result: EstimatorResult) -> tuple[float | None, float | None]:
        if result.status != "ok":
            return None, None
        values = list(result.steady_state_mse.values())
        return float(np.mean(values)), float(np.max(values))

    central = results.get("centralized_kalman")
    floor = mean_and_worst(central)[0] if central is not None else None
    rows = []
    for name, result in results.items():
        mean, worst = mean_and_worst(result)
        ratio = None if mean is None or not floor else mean / floor
        to_information = None if mean is None or not information_floor.mean else mean / information_floor.mean
        rows.append(
            SummaryRow(
                estimator=name,
                mean_mse=mean,
                worst_mse=worst,
                ratio_to_centralized=ratio,
                ratio_to_information_floor=to_information,
            )
        )
    return rows


def compare(
    problem: Problem,
    gain_sets: Mapping[str, GainsLike],
    options: ComparisonOptions | None = None,
    *,
    limits: StochasticLimits | None = None,
) -> ComparisonResult:
    """Run every estimator of ``options.estimators`` on the same draws and summarise.

    ``gain_sets`` holds the gains of each distributed observer by the name the request
    uses: ``"design"`` for the design at hand, ``"design:17"`` for another stored one.

    Raises
    ------
    ProblemError
        Naming each bad field: ``estimators[k]``, ``consensus_gain``, ``noise`` (a comparison
        needs noise), and those of :func:`dse_engine.simulation.stochastic.prepare`.
    """
    options = options or ComparisonOptions()
    errors: list[FieldError] = []
    _check_names(options.estimators, gain_sets, errors)
    gain = default_consensus_gain(problem) if options.consensus_gain is None else options.consensus_gain
    if not (np.isfinite(gain) and gain > 0):
        errors.append(FieldError("consensus_gain", f"consensus_gain must be a finite number > 0, got {gain}"))
    setup = prepare(problem, options, options.steps, limits=limits, errors=errors)
    if setup.noise is None or noise_scale(setup.noise) == 0:
        raise ProblemError([FieldError("noise", "a comparison needs noise: give noise here or in options.noise")])
    x0 = np.random.default_rng(setup.seed).standard_normal((setup.runs, problem.n_states))
    results: dict[str, EstimatorResult] = {}
    for name in options.estimators:
        if name == "centralized_kalman":
            results[name] = _centralized(problem, setup, x0)
        elif name == "local_kalman":
            results[name] = _local(problem, setup, x0)
        elif name == "kalman_consensus":
            results[name] = _consensus(problem, setup, x0, gain)
        else:
            results[name] = _design(problem, as_gains(problem, gain_sets[name]), setup, x0)
    information_floor = _information_floor(problem, setup)
    return ComparisonResult(
        estimators=results,
        summary=_summary(results, information_floor),
        information_floor=information_floor,
        steps=setup.steps,
        consensus_gain=gain,
        sample_period=problem.sample_period,
    )
