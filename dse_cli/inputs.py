"""The local runner's inputs: problem and RESULT.json files, option flags, Monte Carlo flags.

Each command imports the numerics it runs when it runs, so that building the parser does not load them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, get_args

from pydantic import ValidationError

from dse_engine.errors import FieldError, GainsError, ProblemError
from dse_engine.model.options import DesignOptions

if TYPE_CHECKING:
    from dse_engine import DesignResult, Gains, Problem, StochasticOptions


def read_result(path: str) -> DesignResult:
    """A RESULT.json (from ``dse design`` or ``dse submit --wait``); :class:`GainsError` names what is wrong."""
    from dse_engine import DesignResult
    from dse_engine.model.document import errors_from_validation

    try:
        return DesignResult.model_validate_json(Path(path).read_bytes())
    except ValidationError as error:
        problems = errors_from_validation(error)
        raise GainsError([FieldError(item.field, f"{item.message} (in {path})") for item in problems]) from None


def load_gains(problem: Problem, path: str) -> Gains:
    """The gains in a RESULT.json, checked against ``problem``; :class:`GainsError` when it has none."""
    result = read_result(path)
    if result.gains is None:
        raise GainsError(f"{path} has no gains (outcome: {result.outcome.value})")
    return result.gains.to_gains(problem)


def with_overrides(args: argparse.Namespace, problem: Problem) -> Problem:
    """``problem`` with the options given as flags."""
    overrides = {
        key: value
        for key in ("max_iterations", "tolerance", "margin", "start", "lyapunov", "objective", "weights")
        if (value := getattr(args, key, None)) is not None
    }
    if not overrides:
        return problem
    options = problem.options.model_validate({**problem.options.model_dump(), **overrides})
    return problem.with_options(options)


def stochastic_values(args: argparse.Namespace) -> dict[str, Any]:
    """The Monte Carlo flags as StochasticOptions fields (JSON for noise and per-edge loss)."""
    values: dict[str, Any] = {"runs": args.runs, "seed": args.seed}
    if args.noise:
        values["noise"] = json.loads(args.noise)
    if args.link_loss:
        values["link_loss"] = json.loads(args.link_loss)
    return values


def validated_options(model: type[StochasticOptions], values: dict[str, Any]) -> StochasticOptions:
    from dse_engine.model.document import errors_from_validation

    try:
        return model.model_validate(values)
    except ValidationError as error:
        raise ProblemError(errors_from_validation(error)) from None


def add_monte_carlo_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--runs", type=int, default=1, help="Monte Carlo runs (default 1)")
    command.add_argument(
        "--noise", help='covariances as JSON, e.g. \'{"process": 0.01, "measurement": 0.1}\' (default: options.noise)'
    )
    command.add_argument("--link-loss", help='loss probability per message: 0.01, or JSON {"1->2": 0.05}')


def option_choices(name: str) -> list[str]:
    """The values DesignOptions accepts for option ``name``, so that the flags cannot drift from the engine."""
    return list(get_args(DesignOptions.model_fields[name].annotation))


def add_method_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--start", choices=option_choices("start"), help="override options.start ('lmi' is the paper's start)"
    )
    command.add_argument("--lyapunov", choices=option_choices("lyapunov"), help="override options.lyapunov")
    command.add_argument("--objective", choices=option_choices("objective"), help="override options.objective")
