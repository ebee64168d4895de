"""Settings from the environment (prefix ``DSE_``), validated once at start."""

from __future__ import annotations

import os
from dataclasses import fields, replace
from functools import lru_cache
from ipaddress import IPv4Network, IPv6Network, ip_network
from typing import Any, TypeVar

from pydantic import Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from dse_engine import DesignLimits, ProblemLimits, StochasticLimits
from dse_engine.model.limits import machine_memory_mb

_ENGINE_LIMITS = ProblemLimits()
_ENGINE_DESIGN_LIMITS = DesignLimits()
_ENGINE_STOCHASTIC_LIMITS = StochasticLimits()
_Limits = TypeVar("_Limits", ProblemLimits, DesignLimits)


def _cores() -> int:
    return os.cpu_count() or 1


# The private writable memory (VmData) a worker process holds before its first design: its imports (numpy, scipy,
# cvxpy) and thread stacks leave 213–295 MB, and the first small design (the paper's G_b) 259–339 MB, measured with
# 1 and 2 BLAS threads. It counts against the worker's cap (DSE_WORKER_MEMORY_MB), so a design plans for the rest.
WORKER_BASELINE_MB = 350
SMALLEST_WORKER_MEMORY_MB = 512  # the baseline, and room for a small design


def _worker_share(settings: dict[str, Any]) -> int:
    """Three quarters of the machine's memory, shared among the workers: the rest is the server's, the database's
    and the operating system's."""
    return max(SMALLEST_WORKER_MEMORY_MB, int(0.75 * machine_memory_mb() / settings["workers"]))


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DSE_", extra="ignore")

    database_url: str = Field(
        "sqlite:///dse.db",
        description="SQLAlchemy URL; the default is a SQLite file in the working directory.",
    )
    workers: int = Field(default_factory=_cores, ge=1, description="Designs solved at once, one process each.")
    worker_memory_mb: int = Field(
        default_factory=_worker_share,
        ge=SMALLEST_WORKER_MEMORY_MB,
        description="The most memory one worker process may hold, in MB: its private writable memory (heap, arrays,"
        " thread stacks; RLIMIT_DATA) is capped there, about 350 MB of it taken before its first design. A design"
        " that needs more ends failed, saying so, and the worker goes on with the next one; the machine, the API and"
        " the other designs carry on. Default: three quarters of the machine's memory shared among DSE_WORKERS, at"
        " least 512.",
    )
    design_memory_mb: int | None = Field(
        None,
        ge=1,
        description="The memory each design plans for, in MB: the design's planner does not run a rung estimated"
        " above it. Default: DSE_WORKER_MEMORY_MB less the 350 MB a worker holds before its first design. The"
        " worker that runs a design applies its own value, not that of the server that accepted it.",
    )
    worker_blas_threads: int | None = Field(
        None,
        ge=1,
        description="OPENBLAS_NUM_THREADS of each worker process. Default: the environment's value if set, else"
        " CPU count // workers, so that the workers together do not oversubscribe the cores (oversubscribed,"
        " verifying a design of N·n_x = 1000 took 73–132 s instead of 2–8 s).",
    )
    dask_scheduler: str | None = Field(
        None,
        description="Address of a Dask scheduler (tcp://host:port): designs run on its workers instead of"
        " the server's own worker processes.",
    )
    api_keys: SecretStr | None = Field(
        None,
        description="Comma-separated API keys; when set, every endpoint but /health needs"
        " `Authorization: Bearer <key>` and a key sees only the designs it submitted.",
    )

    # Size limits of a problem document; the defaults are the engine's.
    max_states: int = Field(_ENGINE_LIMITS.max_states, ge=1, description="Largest n_x.")
    max_nodes: int = Field(_ENGINE_LIMITS.max_nodes, ge=1, description="Most sensor nodes N.")
    max_stacked_states: int = Field(
        _ENGINE_LIMITS.max_stacked_states, ge=1, description="Largest N·n_x, the side of Q and P."
    )
    max_block_diagonal_stacked_states: int = Field(
        _ENGINE_DESIGN_LIMITS.max_block_diagonal_stacked_states,
        ge=1,
        description="Largest N·n_x for the full block-diagonal SDP; the factor-width path takes larger ones.",
    )
    max_full_stacked_states: int = Field(
        _ENGINE_DESIGN_LIMITS.max_full_stacked_states, ge=1, description='Largest N·n_x with options.lyapunov = "full".'
    )
    max_inputs: int = Field(_ENGINE_LIMITS.max_inputs, ge=0)
    max_outputs_per_node: int = Field(_ENGINE_LIMITS.max_outputs_per_node, ge=0)
    max_edges: int = Field(_ENGINE_LIMITS.max_edges, ge=0)
    max_simulation_steps: int = Field(
        _ENGINE_STOCHASTIC_LIMITS.max_steps, ge=1, description="Largest T accepted by a simulation request."
    )
    max_simulation_runs: int = Field(1_000, ge=1, description="Most Monte Carlo runs of a simulation or comparison.")
    max_simulation_work: int = Field(
        200_000_000, ge=1, description="Largest runs × steps × N·n_x of one simulation or comparison."
    )
    max_study_candidates: int = Field(200, ge=1, description="Most candidate changes of one study; 422 beyond.")
    max_body_bytes: int = Field(4 * 1024 * 1024, ge=1, description="Largest request body; 413 beyond it.")
    max_queued_per_client: int = Field(
        100,
        ge=1,
        description="Most unfinished (queued or running) designs of one API key, or of one client host when"
        " there are no keys; 429 beyond it.",
    )

    # Webhooks (service.webhooks): off until an operator names the hosts they may reach.
    webhook_allowed_hosts: str = Field(
        "",
        description="Comma-separated hosts (names or literal addresses) that webhook URLs may name; empty: webhooks"
        " are off. A listed name must resolve to global addresses only, unless DSE_WEBHOOK_ALLOWED_NETWORKS lists"
        " the address's network; a listed literal address is allowed as it is.",
    )
    webhook_allowed_networks: str = Field(
        "",
        description="Comma-separated networks (CIDR, e.g. 10.1.0.0/16) that an allowed host name may resolve to"
        " even though they are not global (loopback, private, link-local).",
    )
    webhook_timeout_seconds: float = Field(5.0, gt=0, description="How long one delivery attempt may take.")
    webhook_max_attempts: int = Field(8, ge=1, description="Attempts of a message before it is marked failed.")
    webhook_backoff_seconds: float = Field(
        5.0, gt=0, description="The wait before the first retry; it doubles on each retry (with jitter)."
    )
    webhook_max_backoff_seconds: float = Field(
        3600.0, gt=0, description="The longest wait between two attempts, a Retry-After answer included."
    )
    webhook_delay_seconds: float = Field(0.0, ge=0, description="The wait before a message's first attempt.")
    webhook_poll_seconds: float = Field(1.0, gt=0, description="How often the delivery loop looks for due messages.")

    max_attempts: int = Field(3, ge=1, description="Runs of a design whose worker died before it is marked failed.")
    heartbeat_seconds: float = Field(5.0, gt=0, description="How often the server renews its running designs.")
    lease_seconds: float = Field(
        30.0, gt=0, description="A running design whose heartbeat is older than this is requeued."
    )
    poll_seconds: float = Field(0.5, gt=0, description="How often an idle worker looks for a queued design.")
    retry_after_seconds: int = Field(
        2,
        ge=1,
        description="The poll interval the API suggests (Retry-After) on a 202 and on a poll of an unfinished"
        " design or study.",
    )
    events_poll_seconds: float = Field(
        0.5, gt=0, description="How often an event stream (GET /designs/{id}/events) reads the database."
    )
    events_keepalive_seconds: float = Field(
        15.0, gt=0, description="An event stream with nothing new sends a keep-alive comment this often."
    )

    @model_validator(mode="after")
    def _lease_outlasts_heartbeats(self) -> Settings:
        # A lease shorter than two heartbeats would requeue designs that are running fine.
        if self.lease_seconds < 2 * self.heartbeat_seconds:
            raise ValueError(
                f"DSE_LEASE_SECONDS ({self.lease_seconds:g}) must be at least twice"
                f" DSE_HEARTBEAT_SECONDS ({self.heartbeat_seconds:g})"
            )
        return self

    @model_validator(mode="after")
    def _webhook_networks_parse(self) -> Settings:
        try:
            self.webhook_allowed_network_list  # noqa: B018 -- parsed for its errors
        except ValueError as error:
            raise ValueError(f"DSE_WEBHOOK_ALLOWED_NETWORKS: {error}") from None
        return self

    @property
    def api_key_list(self) -> tuple[str, ...]:
        if self.api_keys is None:
            return ()
        return tuple(key.strip() for key in self.api_keys.get_secret_value().split(",") if key.strip())

    @property
    def webhook_allowed_host_list(self) -> tuple[str, ...]:
        return tuple(host.strip().lower() for host in self.webhook_allowed_hosts.split(",") if host.strip())

    @property
    def webhook_allowed_network_list(self) -> tuple[IPv4Network | IPv6Network, ...]:
        return tuple(ip_network(net.strip()) for net in self.webhook_allowed_networks.split(",") if net.strip())

    @property
    def stochastic_limits(self) -> StochasticLimits:
        return StochasticLimits(
            max_steps=self.max_simulation_steps, max_runs=self.max_simulation_runs, max_work=self.max_simulation_work
        )

    @property
    def problem_limits(self) -> ProblemLimits:
        """The size limits a problem document is parsed under (422 beyond them)."""
        return self._engine_limits(ProblemLimits)

    @property
    def design_budget_mb(self) -> int:
        """The memory each design plans for (DSE_DESIGN_MEMORY_MB, else what the worker's cap leaves)."""
        if self.design_memory_mb is not None:
            return self.design_memory_mb
        # The baseline is a fixed cost of the process, not a share of it: a fraction of the cap would leave a small
        # worker less than its baseline and keep gigabytes unplanned on a large one.
        return max(self.worker_memory_mb // 4, self.worker_memory_mb - WORKER_BASELINE_MB)

    @property
    def design_limits(self) -> DesignLimits:
        """Where each program stops being affordable: what a design is refused for, and how ``auto`` routes."""
        return replace(self._engine_limits(DesignLimits), memory_budget_mb=self.design_budget_mb)

    def _engine_limits(self, kind: type[_Limits]) -> _Limits:
        # A limit the engine adds before these settings name it keeps the engine's default.
        named = type(self).model_fields
        return kind(**{limit.name: getattr(self, limit.name) for limit in fields(kind) if limit.name in named})


@lru_cache
def get_settings() -> Settings:
    return Settings()
