"""``dse analyze``: the paper's assumptions for a problem document, as JSON."""

from __future__ import annotations

import argparse

from dse_cli.output import EXIT_OK, write_json


def run(args: argparse.Namespace) -> int:
    from dse_engine import analyze, load_problem

    write_json(analyze(load_problem(args.problem)).to_dict(), args.output)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    analyze_cmd = commands.add_parser("analyze", help="check the paper's assumptions; prints JSON")
    analyze_cmd.add_argument("problem", help="problem document (JSON)")
    analyze_cmd.add_argument("--output", "-o", help="write the JSON here instead of stdout")
    analyze_cmd.set_defaults(run=run)
