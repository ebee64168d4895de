"""``dse design``: design and verify gains in this process; ``--plan`` prints the programs it would run."""

from __future__ import annotations

import argparse
import sys

from dse_cli.inputs import add_method_flags, add_problem_flags, with_overrides
from dse_cli.output import EXIT_OK, ending, print_iteration, write_json
from service.status import Status


def run(args: argparse.Namespace) -> int:
    from dse_engine import design, load_problem

    problem = with_overrides(args, load_problem(args.problem))
    if args.plan:
        from dse_engine import plan

        ladder = plan(problem)
        if args.output:
            write_json(ladder.to_dict(), args.output)
        else:
            print(ladder.to_text())
        return EXIT_OK
    progress = None if args.quiet else (lambda record: print_iteration(record.to_dict()))
    result = design(problem, on_iteration=progress)
    programs = [row.program for row in result.history]
    options = problem.options.model_dump(mode="json")
    code, closing = ending(Status.SUCCEEDED, result.outcome.value, result.message, options=options, programs=programs)
    print(f"{closing} ({result.seconds:.1f} s)", file=sys.stderr)
    write_json(result.to_document(), args.output)
    return code


def add_command(commands: argparse._SubParsersAction) -> None:
    design_cmd = commands.add_parser("design", help="design and verify observer gains; progress on stderr")
    design_cmd.add_argument("problem", help="problem document (JSON)")
    design_cmd.add_argument("--output", "-o", help="write RESULT.json here instead of stdout")
    design_cmd.add_argument("--max-iterations", type=int, help="override options.max_iterations")
    design_cmd.add_argument("--tolerance", type=float, help="override options.tolerance")
    design_cmd.add_argument("--margin", type=float, help="override options.margin")
    add_method_flags(design_cmd)
    add_problem_flags(design_cmd)
    design_cmd.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    design_cmd.add_argument(
        "--plan", action="store_true", help="print the programs the design would try, in order, and solve nothing"
    )
    design_cmd.set_defaults(run=run)
