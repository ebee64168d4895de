"""The settings of a design as the problem document gives them: ``options`` (:class:`DesignOptions`)
and its ``noise`` (:class:`NoiseSpec`).

Pydantic models only, without numpy: the ``dse`` parser offers the choices of these fields
(``typing.get_args``) without loading the numerics. :mod:`dse_engine.model.problem` checks them
against a problem's sizes and :mod:`dse_engine.model.noise` turns the covariances into matrices.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    StrictBool,
    StrictInt,
    Tag,
    model_validator,
)
from pydantic_core import PydanticCustomError


def _number(value: Any) -> Any:
    """A matrix entry is a number as JSON writes one: text ("1.5") and booleans are refused, not
    converted, as a misquoted or mistyped entry is more likely a mistake than a number."""
    if isinstance(value, str | bytes):
        raise PydanticCustomError(
            "float_type", "Input should be a valid number, not the text {text}", {"text": repr(value)}
        )
    if isinstance(value, bool):
        raise PydanticCustomError(
            "float_type", "Input should be a valid number, not {value}", {"value": str(value).lower()}
        )
    return value


def _covariance_form(value: Any) -> str:
    return "matrix" if isinstance(value, list) else "variance"


# A matrix entry or a variance: an int or a float (JSON numbers), never a string or a boolean.
Number = Annotated[float, BeforeValidator(_number)]
Integer = Annotated[int, BeforeValidator(_number)]
# A variance σ² (σ²I) or a matrix; an error's path says which form it was read as (…process.variance).
CovarianceSpec = Annotated[
    Annotated[Number, Tag("variance")] | Annotated[list[list[Number]], Tag("matrix")],
    Discriminator(_covariance_form),
]


class RandomDelaySpec(BaseModel):
    """Random delays on an edge (dse_engine.checks.random_delays): each step its message is d steps old, d drawn
    afresh from these probabilities of 0, 1, …, D steps, independently of other steps and edges."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    model: Literal["random"] = Field(description="The delay model: random.")
    probabilities: list[Annotated[Number, Field(ge=0, le=1)]] = Field(
        min_length=1, description="The probabilities of 0, 1, …, D steps late; they sum to 1."
    )

    @model_validator(mode="after")
    def _a_law(self) -> RandomDelaySpec:
        total = sum(self.probabilities)
        if abs(total - 1) > 1e-9:
            raise PydanticCustomError("delay_law", "probabilities sum to {total}, not 1", {"total": f"{total:.12g}"})
        return self

    def law(self) -> tuple[float, ...]:
        """The probabilities, without the zeros after the longest delay that occurs."""
        last = max(d for d, p in enumerate(self.probabilities) if p > 0)
        return tuple(float(p) for p in self.probabilities[: last + 1])


def _edge_delay_form(value: Any) -> str:
    return "random" if isinstance(value, dict | RandomDelaySpec) else "steps"


def _delay_form(value: Any) -> str:
    if isinstance(value, dict) and "model" not in value:
        return "per_edge"
    return _edge_delay_form(value)


# One edge's delay: steps, or random delays; a link_delay is one for every edge, or per edge '<source>-><target>'.
# An error's path says which form (…link_delay.steps, …link_delay.random.probabilities).
EdgeDelaySpec = Annotated[
    Annotated[StrictInt, Tag("steps")] | Annotated[RandomDelaySpec, Tag("random")],
    Discriminator(_edge_delay_form),
]
DelaySpec = Annotated[
    Annotated[StrictInt, Tag("steps")]
    | Annotated[RandomDelaySpec, Tag("random")]
    | Annotated[dict[str, EdgeDelaySpec], Tag("per_edge")],
    Discriminator(_delay_form),
]
RANDOM_DELAY_FORM = (
    ' Random delays: {"model": "random", "probabilities": [p_0, p_1, …, p_D]} for every edge or per edge, the'
    " message of each step d steps old with probability p_d, drawn afresh every step and edge; the exact"
    " steady-state MSE is then that of the second-moment recursion over the delays."
)


class NoiseSpec(BaseModel):
    """Covariances as the problem document gives them."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    process: CovarianceSpec = Field(
        0.0, description="Σ_w of the process noise w(t): an n×n matrix, or a number σ² meaning σ²I."
    )
    measurement: CovarianceSpec | dict[str, CovarianceSpec] = Field(
        default_factory=dict,
        description=(
            "Σ_i of each node's measurement noise v_i(t), by node id: a p_i×p_i matrix or a number σ²"
            " (σ²I); one number applies to every node. Nodes not listed measure without noise."
        ),
    )


class GilbertElliottSpec(BaseModel):
    """Bursty loss on an edge (dse_engine.model.loss_model): a two-state Markov chain, the message lost while
    the chain is bad. Given as its rates (p_fail, p_recover) or as its means (mean_loss, mean_burst)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    model: Literal["gilbert_elliott"] = Field(description="The loss model: gilbert_elliott.")
    p_fail: Number | None = Field(None, ge=0, le=1, description="a: the probability of going good → bad in a step.")
    p_recover: Number | None = Field(
        None, gt=0, le=1, description="b: the probability of going bad → good in a step (mean burst 1/b)."
    )
    mean_loss: Number | None = Field(
        None, ge=0, lt=1, description="a/(a + b): the fraction of messages lost in the long run."
    )
    mean_burst: Number | None = Field(None, ge=1, description="1/b: the mean number of consecutive losses.")

    @model_validator(mode="after")
    def _one_form(self) -> GilbertElliottSpec:
        rates = (self.p_fail is not None, self.p_recover is not None)
        means = (self.mean_loss is not None, self.mean_burst is not None)
        if any(rates) and any(means):
            raise PydanticCustomError(
                "loss_model_form", "give p_fail and p_recover, or mean_loss and mean_burst, not both forms"
            )
        if not (all(rates) or all(means)):
            missing = [
                name
                for name, given in zip(("p_fail", "p_recover", "mean_loss", "mean_burst"), rates + means, strict=True)
                if not given
            ]
            wanted = missing[:1] if sum(rates + means) == 1 else ["p_fail and p_recover (or mean_loss and mean_burst)"]
            raise PydanticCustomError("missing", "{fields} missing", {"fields": " and ".join(wanted)})
        if all(means) and self.mean_loss / (self.mean_burst * (1 - self.mean_loss)) > 1:
            m, burst = self.mean_loss, self.mean_burst
            raise PydanticCustomError(
                "loss_model_means",
                f"mean_loss {m:g} with mean_burst {burst:g} needs p_fail = m/(L(1 − m)) = {m / (burst * (1 - m)):.6g}"
                f" > 1: at that mean loss the mean burst must be at least m/(1 − m) = {m / (1 - m):.6g}",
            )
        return self


def _edge_loss_form(value: Any) -> str:
    return "gilbert_elliott" if isinstance(value, dict | GilbertElliottSpec) else "probability"


def _link_loss_form(value: Any) -> str:
    if isinstance(value, dict) and "model" not in value:
        return "per_edge"
    return _edge_loss_form(value)


# One edge's loss: a probability p (independent loss) or a chain; a link_loss is one for every edge, or per edge.
EdgeLossSpec = Annotated[
    Annotated[Number, Tag("probability")] | Annotated[GilbertElliottSpec, Tag("gilbert_elliott")],
    Discriminator(_edge_loss_form),
]
LinkLossSpec = Annotated[
    Annotated[Number, Tag("probability")]
    | Annotated[GilbertElliottSpec, Tag("gilbert_elliott")]
    | Annotated[dict[str, EdgeLossSpec], Tag("per_edge")],
    Discriminator(_link_loss_form),
]
LINK_LOSS_FORMS = (
    " A lost message makes its receiver use its own estimate in place of the neighbour's. Bursty loss: an object"
    ' {"model": "gilbert_elliott", "p_fail": a, "p_recover": b} (or "mean_loss": a/(a + b), "mean_burst": 1/b)'
    " for every edge or per edge, each edge a two-state Markov chain good → bad with probability a and bad → good"
    " with b per step, its message lost while bad, started in its stationary distribution; p is the chain"
    " a = p, b = 1 − p."
)


def loses_messages(link_loss: LinkLossSpec | None) -> bool:
    """Whether a link_loss as given loses any message (some edge's mean loss above 0)."""
    if link_loss is None:
        return False
    if isinstance(link_loss, dict):
        return any(loses_messages(spec) for spec in link_loss.values())
    if isinstance(link_loss, GilbertElliottSpec):
        return bool(link_loss.p_fail or link_loss.mean_loss)
    return link_loss != 0


def delays_messages(link_delay: DelaySpec | None) -> bool:
    """Whether a link_delay as given makes any message late (a delay above 0, or a random delay that can be)."""
    if link_delay is None:
        return False
    if isinstance(link_delay, dict):
        return any(delays_messages(spec) for spec in link_delay.values())
    if isinstance(link_delay, RandomDelaySpec):
        return len(link_delay.law()) > 1
    return link_delay != 0


# The consensus weights W of a design (dse_engine.model.weights).
WeightKind = Literal["identity", "uniform", "metropolis"]
# What a design optimises (options.objective); a study (dse_engine.studies.study) ranks its candidates by the same.
Objective = Literal["feasible", "fastest", "min_variance"]


class DesignOptions(BaseModel):
    """Settings of Algorithm 1; the ``options`` object of the problem document."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_iterations: int = Field(
        100,
        ge=1,
        le=10_000,
        description="Most CCL iterations after the LMI start (Algorithm 1; refused where the design does not run it).",
    )
    tolerance: float = Field(
        1e-6,
        gt=0,
        le=1,
        description=(
            "Stop once the spectral norm ‖Q_k P_k − I‖ falls below this (Algorithm 1; refused where the design"
            " does not run it)."
        ),
    )
    margin: float = Field(
        1e-6,
        gt=0,
        le=1,
        description="Strict inequalities X ≺ 0 are imposed as X ⪯ −margin·I (and Q ⪰ margin·I).",
    )
    lyapunov: Literal["auto", "full", "block_diagonal", "factor_width"] = Field(
        "auto",
        description=(
            "full: Algorithm 1 with a full Lyapunov matrix Q (the paper). block_diagonal: one SDP with"
            " Q = diag(Q_1..Q_N), which scales to large networks but is more conservative. factor_width: the"
            " block-diagonal LMI as a sum of 2n×2n pieces on the graph's pairs, cheapest and most conservative."
            " auto: from N·n_x = 100 the factor-width certificate first, then the block-diagonal programs where"
            " affordable, the full-Q iteration only where it is affordable and needed."
        ),
    )
    objective: Objective = Field(
        "feasible",
        description=(
            "feasible: any verified observer. fastest: the smallest certified decay rate λ (ρ(S) ≤ λ)."
            " min_variance: the smallest certified steady-state mean-square error under options.noise."
        ),
    )
    rate: float | None = Field(
        None,
        gt=0,
        le=1,
        description="Required decay rate r: a design that cannot certify ρ(S) ≤ r ends not_found.",
    )
    noise: NoiseSpec | None = Field(
        None,
        description="Process and measurement noise covariances; required by objective min_variance.",
    )
    start: Literal["block_diagonal", "lmi"] = Field(
        "block_diagonal",
        description=(
            "Start of Algorithm 1 in full mode. lmi: the feasibility LMI (iter_LMI), as in the paper."
            " block_diagonal: the complementary point Q_0 = diag(Q_i), P_0 = Q_0⁻¹ from the"
            " block-diagonal SDP when it is feasible (else the lmi start). Refused where the design does not run"
            " Algorithm 1 (any objective but feasible, options.rate, options.link_loss, lyapunov block_diagonal or"
            " factor_width)."
        ),
    )
    detectability_tolerance: float = Field(1e-9, gt=0, le=1e-2, description="Relative tolerance of the PBH rank tests.")
    weights: WeightKind = Field(
        "identity",
        description=(
            "The consensus weights ϖ_ij of the returned W (rows sum to 1, zero off the graph); M is adjusted"
            " so that S, and so ρ(S) and the verification, are the same for every choice. identity (the"
            " default, W = I, all coupling in M): the gains exactly as the SDP yields them. uniform:"
            " ϖ_ij = 1/(1 + |𝒩_i|) for j ∈ 𝒩_i ∪ {i}. metropolis: ϖ_ij = 1/(1 + max(|𝒩_i|, |𝒩_j|)) for"
            " j ∈ 𝒩_i and ϖ_ii = 1 − Σ_j ϖ_ij (𝒩_i: the nodes that node i receives from)."
        ),
    )
    link_loss: LinkLossSpec | None = Field(
        None,
        description=(
            "Design for lost messages: the probability p ∈ [0, 1) that a message is lost in a step, independently"
            " per edge and step, for every edge; or {'<source>-><target>': p} per edge (edges not listed lose"
            " nothing), as a simulation's link_loss. Every objective then designs for that loss: a feasible design"
            " is mean-square stable at it (checked exactly from the gains), fastest certifies a mean-square decay"
            " rate, min_variance minimises a bound on the lossy steady-state MSE. Block-diagonal programs only."
            + LINK_LOSS_FORMS
            + " With bursty loss the objective is feasible: the gains are accepted only if the exact Markov test"
            " (dse_engine.checks.markov_loss) proves them mean-square stable under it."
        ),
    )
    link_delay: DelaySpec | None = Field(
        None,
        description=(
            "Design for late messages: the steps d ≥ 0 by which every edge delivers its messages late, or"
            " {'<source>-><target>': d} per edge (edges not listed: 0). Node i then uses A^d x̂_j(t − d) (plus the"
            " known inputs of those d steps) in place of x̂_j(t). The gains designed without delays are the start"
            " of a local search on the delayed error system (augmented by the delayed copies): feasible keeps it"
            " stable, min_variance lowers its exact MSE, fastest its spectral radius; verification and"
            " performance are then those of the delayed error system, which the result says. Not with"
            " link_loss or rate. Random delays"
            ' ({"model": "random", "probabilities": [p_0, …, p_D]}, for every edge or per edge): the design'
            " without delays and the delay search's gains for each edge's longest and most probable delay are"
            " candidates, each accepted only if proven mean-square stable under the random delays, the lowest"
            " exact MSE kept (up to 128 states of the delayed error system)."
        ),
    )
    loss_margin: StrictBool = Field(  # true or false as JSON writes them, not 0 or "yes"
        False,
        description=(
            "Also compute performance.loss_margin, the largest uniform loss probability the designed gains stay"
            " mean-square stable at (up to N·n_x = 400; about ten spectral radii of the second-moment map, the"
            " costliest figure of a large design). Computed anyway when options.link_loss is given; otherwise"
            " loss_margin is null and loss_note says how to ask."
        ),
    )
