"""``dse simulate``: the observers of a design run forward, deterministic or Monte Carlo."""

from __future__ import annotations

import argparse
import json
import sys

from dse_cli.inputs import DELAY_HELP, add_monte_carlo_flags, load_gains, stochastic_values, validated_options
from dse_cli.output import EXIT_OK, write_json


def run(args: argparse.Namespace) -> int:
    from dse_engine import StochasticOptions, load_problem, simulate, simulate_stochastic
    from dse_engine.model.options import delays_messages, loses_messages
    from dse_engine.simulation.noisy_trajectories import stochastic_trajectories

    problem = load_problem(args.problem)
    gains = load_gains(problem, args.result)
    given = {
        "x0": json.loads(args.x0) if args.x0 else None,
        "xhat0": json.loads(args.xhat0) if args.xhat0 else None,
        "inputs": json.loads(args.input) if args.input else None,
    }
    options = validated_options(StochasticOptions, stochastic_values(args))
    lossy = loses_messages(options.link_loss)
    late = delays_messages(options.link_delay)  # late messages are simulated by the stochastic path, noise or not
    if options.noise is None and problem.noise is None and not lossy and not late and options.runs == 1:
        simulation = simulate(problem, gains, args.steps, seed=args.seed, trajectories=args.trajectories, **given)
        note, document = simulation.precision_note, simulation.to_dict()
    else:
        statistics = simulate_stochastic(problem, gains, args.steps, options, **given)
        document = statistics.model_dump(mode="json")
        note = statistics.precision_note
        if args.trajectories:
            trajectories = stochastic_trajectories(problem, gains, args.steps, options, **given)
            document["trajectories"] = trajectories.to_dict()
            note = note or trajectories.precision_note
    if note:
        print(f"note: {note}", file=sys.stderr)
    if document.get("trust_note"):
        print(f"note: {document['trust_note']}", file=sys.stderr)
    write_json(document, args.output)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    simulate_cmd = commands.add_parser("simulate", help="simulate the observers of a design")
    simulate_cmd.add_argument("problem", help="problem document (JSON)")
    simulate_cmd.add_argument("result", help="RESULT.json written by `dse design` or `dse submit --wait`")
    simulate_cmd.add_argument("--steps", type=int, default=50, help="number of steps T (default 50)")
    simulate_cmd.add_argument("--seed", type=int, default=0, help="seed for x(0) and x̂_i(0) (default 0)")
    simulate_cmd.add_argument("--x0", help="x(0) as a JSON list")
    simulate_cmd.add_argument("--xhat0", help="x̂_i(0) as a JSON list (one vector, or one per node)")
    simulate_cmd.add_argument("--input", help="u as a JSON list (constant) or list of lists (per step)")
    simulate_cmd.add_argument("--trajectories", action="store_true", help="also return x(t) and x̂_i(t)")
    add_monte_carlo_flags(simulate_cmd)
    simulate_cmd.add_argument("--link-delay", help=DELAY_HELP)
    simulate_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    simulate_cmd.set_defaults(run=run)
