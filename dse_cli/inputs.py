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


# Flags that override the document's options, by DesignOptions field.
OPTION_FLAGS = (
    "max_iterations",
    "tolerance",
    "margin",
    "start",
    "lyapunov",
    "objective",
    "weights",
    "rate",
    "noise",
    "link_loss",
    "link_delay",
)


def _json(text: str, flag: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise ProblemError(f"{flag} '{text}' is neither numbers nor JSON: {error}") from None


def noise_value(text: str) -> Any:
    """``--noise``: ``PROCESS,MEASUREMENT`` (two variances σ², each σ²I) or the NoiseSpec as JSON."""
    parts = text.split(",")
    if len(parts) == 2 and not text.lstrip().startswith(("{", "[")):
        try:
            process, measurement = (float(part) for part in parts)
        except ValueError:
            pass
        else:
            return {"process": process, "measurement": measurement}
    value = _json(text, "--noise")
    if not isinstance(value, dict):
        raise ProblemError(
            f"--noise '{text}': give two variances PROCESS,MEASUREMENT (e.g. 0.01,0.1) or a JSON object"
            ' {"process": …, "measurement": …}'
        )
    return value


def loss_value(text: str) -> Any:
    """``--link-loss``: one probability for every edge, or JSON ``{"<source>-><target>": p}``."""
    return _json(text, "--link-loss")


def delay_value(text: str) -> Any:
    """``--link-delay``: steps late for every edge, or JSON ``{"<source>-><target>": d}``."""
    return _json(text, "--link-delay")


_PARSED = {"noise": noise_value, "link_loss": loss_value, "link_delay": delay_value}


def with_overrides(args: argparse.Namespace, problem: Problem) -> Problem:
    """``problem`` with the options given as flags; :class:`ProblemError` names an option the flags make invalid."""
    from dse_engine.model.document import errors_from_validation

    overrides = {
        key: _PARSED[key](value) if key in _PARSED else value
        for key in OPTION_FLAGS
        if (value := getattr(args, key, None)) is not None
    }
    if not overrides:
        return problem
    try:
        options = problem.options.model_validate({**problem.options.model_dump(), **overrides})
    except ValidationError as error:
        raise ProblemError(
            [FieldError(f"options.{item.field}", f"options.{item}") for item in errors_from_validation(error)]
        ) from None
    return problem.with_options(options)


def stochastic_values(args: argparse.Namespace) -> dict[str, Any]:
    """The Monte Carlo flags as StochasticOptions fields."""
    values: dict[str, Any] = {"runs": args.runs, "seed": args.seed}
    if args.noise:
        values["noise"] = noise_value(args.noise)
    if args.link_loss:
        values["link_loss"] = loss_value(args.link_loss)
    if getattr(args, "link_delay", None):  # simulate has the flag, compare does not
        values["link_delay"] = delay_value(args.link_delay)
    return values


def validated_options(model: type[StochasticOptions], values: dict[str, Any]) -> StochasticOptions:
    from dse_engine.model.document import errors_from_validation

    try:
        return model.model_validate(values)
    except ValidationError as error:
        raise ProblemError(errors_from_validation(error)) from None


NOISE_HELP = (
    "process and measurement variances σ² (each σ²I), e.g. 0.01,0.1, or the noise as JSON:"
    ' \'{"process": 0.01, "measurement": {"1": 0.1}}\''
)
LOSS_HELP = (
    'loss probability per message: 0.01, JSON {"1->2": 0.05}, or bursty loss'
    ' {"model": "gilbert_elliott", "p_fail": 0.03, "p_recover": 0.3}'
)
DELAY_HELP = (
    'steps each message arrives late: 2, JSON {"1->2": 3}, or random delays'
    ' {"model": "random", "probabilities": [0.5, 0.3, 0.2]}'
)


def add_monte_carlo_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--runs", type=int, default=1, help="Monte Carlo runs (default 1)")
    command.add_argument("--noise", help=f"{NOISE_HELP} (default: options.noise)")
    command.add_argument("--link-loss", help=LOSS_HELP)


def option_choices(name: str) -> list[str]:
    """The values DesignOptions accepts for option ``name``, so that the flags cannot drift from the engine."""
    return list(get_args(DesignOptions.model_fields[name].annotation))


def add_method_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--start", choices=option_choices("start"), help="override options.start ('lmi' is the paper's start)"
    )
    command.add_argument("--lyapunov", choices=option_choices("lyapunov"), help="override options.lyapunov")
    command.add_argument("--objective", choices=option_choices("objective"), help="override options.objective")


def add_problem_flags(command: argparse.ArgumentParser) -> None:
    """Flags for the options that describe the problem rather than the method: noise, loss, delay, required rate."""
    command.add_argument("--noise", help=f"override options.noise: {NOISE_HELP}")
    command.add_argument("--link-loss", help=f"override options.link_loss: {LOSS_HELP}")
    command.add_argument("--link-delay", help=f"override options.link_delay: {DELAY_HELP}")
    command.add_argument(
        "--rate", type=float, help="override options.rate: the ρ(S) the design must certify, in (0, 1)"
    )
