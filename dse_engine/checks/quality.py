"""What a design proves and how well its observer performs: two parts of every result.

``Certificate`` holds the bounds that the design's Lyapunov matrix proves, each
re-checked from that matrix and the gains, never taken from the solver.
``Performance`` holds figures measured on the error matrix S itself.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class Certificate(BaseModel):
    model_config = ConfigDict(frozen=True)

    lyapunov: Literal["block_diagonal", "factor_width", "full"] = Field(
        description="The structure of the Lyapunov matrix Q that proves the bounds."
    )
    rate_bound: float | None = Field(
        None, description="λ with SᵀQS ⪯ λ²Q, re-checked: ρ(S) ≤ λ and ‖e(t)‖ ≤ c·λᵗ‖e(0)‖."
    )
    mse_bound: float | None = Field(
        None, description="A bound on Σ_i E‖e_i‖² in steady state under options.noise, re-checked; null without noise."
    )
    mean_square_rate: float | None = Field(
        None,
        description=(
            "With options.link_loss: λ with S̄ᵀQS̄ + Σ_k p_k(1 − p_k) G_kᵀQG_k ⪯ λ²Q (S̄ the mean error matrix, G_k"
            " the change a lost message k makes), re-checked from Q and the gains: E‖e(t)‖² ≤ c·λ^{2t}‖e(0)‖², so"
            " the errors are mean-square stable at that loss when λ < 1. Null without link_loss or when Q does"
            " not certify λ < 1."
        ),
    )
    lossy_mse_bound: float | None = Field(
        None,
        description=(
            "With options.link_loss and noise: a bound on Σ_i E‖e_i‖² in steady state at that loss, re-checked from"
            " Q and the gains (tr(VQ)/λ_min(Q − S̄ᵀQS̄ − Σ_k p_k(1 − p_k) G_kᵀQG_k)); null when Q does not prove one."
        ),
    )


class Performance(BaseModel):
    model_config = ConfigDict(frozen=True)

    spectral_radius: float = Field(description="ρ(S): the asymptotic decay rate of the error per step.")
    settling_steps: int | None = Field(
        None, description="Steps until ‖S^t‖₂ ≤ 0.01; null if not reached within the horizon examined."
    )
    peak_gain: float = Field(description="max_t ‖S^t‖₂: the transient growth that the non-normality of S causes.")
    rate_floor: float = Field(
        description=(
            "Largest |λ| among the modes no sensor observes (0 when (C, A) is observable): no observer of any"
            " kind makes its error decay faster along them."
        )
    )
    steady_state_mse: dict[str, float] | None = Field(
        None, description="E‖x − x̂_i‖² in steady state per node, exact (discrete Lyapunov equation); with noise."
    )
    centralized_kalman_mse: dict[str, float] | None = Field(
        None, description="The same for the centralised steady-state Kalman predictor with all sensors: the floor."
    )
    information_floor_mse: dict[str, float] | None = Field(
        None,
        description=(
            "Per node i, tr Cov(x(t) | y_j(τ), τ ≤ t − 1 − d(j, i)), d the hop distance from j to i: the least"
            " steady-state MSE of any estimator, linear or not, with eq. (observer)'s timing (one message per edge"
            " per step, each computed from measurements up to the step before). Where the design meets it, only a"
            " change of network or sensors lowers the MSE. Null without noise, above"
            " dse_engine.checks.information_floor.MAX_FLOOR_STEPS, or when some node has no finite floor."
        ),
    )
    loss_margin: float | None = Field(
        None,
        description=(
            "The largest probability p, to 10⁻³, with which every message may be lost (independently per edge and"
            " step) while the errors stay mean-square stable on all of [0, p]; 1 if stable at p = 1. Computed when"
            " asked for: with options.loss_margin = true or options.link_loss, up to N·n_x = 400. Null otherwise,"
            " with loss_note saying why (and how to ask)."
        ),
    )
    loss_floor: float | None = Field(
        None,
        description=(
            "min over nodes i and unstable modes λ that node i cannot detect alone of |λ|^(−2/|N_i|), capped at 1:"
            " no gains are mean-square stable at this uniform loss probability or above (loss_margin ≤ loss_floor)."
        ),
    )
    mean_square_spectral_radius: float | None = Field(
        None,
        description=(
            "With options.link_loss: ρ(T_p) of the error's second-moment map at that loss, computed exactly from"
            " the gains (not from the solver): mean-square stable iff < 1; E‖e(t)‖² decays like ρ(T_p)^t. Null"
            " without link_loss or when it did not converge."
        ),
    )
    lossy_steady_state_mse: dict[str, float] | None = Field(
        None,
        description=(
            "E‖x − x̂_i‖² in steady state per node with noise and options.link_loss (exact, second moment); null"
            " without that option."
        ),
    )
    loss_model: Literal["independent", "gilbert_elliott"] | None = Field(
        None,
        description=(
            "With options.link_loss: the loss model mean_square_spectral_radius and lossy_steady_state_mse are"
            " for. gilbert_elliott: some edge's loss has memory, and both are those of the Markov jump error system"
            " (exact; dse_engine.checks.markov_loss), ρ its second-moment map's spectral radius. Null without"
            " link_loss."
        ),
    )
    loss_note: str | None = Field(None, description="Why a loss figure is null, or how to read loss_margin.")
    link_delay: dict[str, int] | None = Field(
        None,
        description=(
            "With options.link_delay: the steps each edge '<source>-><target>' delivers late. spectral_radius,"
            " settling_steps, peak_gain and steady_state_mse are then those of the delayed error system (the"
            " errors augmented by their delayed copies and the process noise of the delay), and"
            " information_floor_mse counts each edge as 1 + its delay hops. Null without delays."
        ),
    )
    link_delay_probabilities: dict[str, list[float]] | None = Field(
        None,
        description=(
            "With random delays in options.link_delay: each edge's probabilities of 0, 1, … steps late (link_delay"
            " then gives its longest). spectral_radius is then ρ(T)^(1/2) of the second-moment map T over the"
            " delays (mean_square_spectral_radius is ρ(T)), settling_steps and peak_gain those of the mean error,"
            " steady_state_mse exact, and information_floor_mse the floor with each edge at its shortest delay."
            " Null otherwise."
        ),
    )
    delayed_states: int | None = Field(
        None, description="With options.link_delay: the size of the delayed error system, (D + 1)·N·n_x + D·n_x."
    )
