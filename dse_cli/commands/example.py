"""``dse example paper``: the paper's simulation example, or its problem files."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dse_cli.inputs import add_method_flags, with_overrides
from dse_cli.output import EXIT_OK, print_iteration, write_json
from dse_engine.examples import PAPER_CASES, paper_document, paper_problem


def run(args: argparse.Namespace) -> int:
    cases = list(PAPER_CASES) if args.case == "all" else [args.case]
    if args.write_dir:
        directory = Path(args.write_dir)
        directory.mkdir(parents=True, exist_ok=True)
        for case in cases:
            path = directory / PAPER_CASES[case]
            path.write_text(json.dumps(paper_document(case), indent=1) + "\n", encoding="utf-8")
            print(path)
        return EXIT_OK
    from dse_engine import analyze, design, simulate  # here: writing the files needs no solver

    summary = []
    for case in cases:
        problem = with_overrides(args, paper_problem(case))
        analysis = analyze(problem)
        print(f"== paper case {case}", file=sys.stderr)
        for finding in analysis.findings:
            print(f"   {finding}", file=sys.stderr)
        result = design(problem, on_iteration=None if args.quiet else lambda r: print_iteration(r.to_dict()))
        row: dict[str, Any] = {
            "case": case,
            "marginally_jointly_detectable": analysis.marginally_jointly_detectable,
            "minimal_strong_digraph": analysis.minimal_strong_digraph,
            "outcome": result.outcome.value,
            "message": result.message,
            "iterations": result.iterations,
            "seconds": round(result.seconds, 2),
        }
        if result.verification is not None:
            row["spectral_radius"] = result.verification.spectral_radius
        if result.gains is not None:
            norms = simulate(problem, result.gains, args.steps, seed=0).error_norms
            row[f"max_error_norm_at_step_{args.steps}"] = float(norms[-1].max())
        print(f"   {result.outcome.value}: {result.message} ({result.seconds:.1f} s)", file=sys.stderr)
        summary.append(row)
    write_json({"paper_example": summary}, args.output)
    return EXIT_OK


def add_command(commands: argparse._SubParsersAction) -> None:
    example_cmd = commands.add_parser("example", help="the paper's simulation example")
    example_cmd.add_argument("name", choices=["paper"], help="which example")
    example_cmd.add_argument("--case", choices=[*PAPER_CASES, "all"], default="all")
    example_cmd.add_argument("--steps", type=int, default=60, help="simulation steps for the summary")
    example_cmd.add_argument("--write-dir", help="write the example problem files here and stop")
    example_cmd.add_argument("--output", "-o", help="write the summary JSON here instead of stdout")
    add_method_flags(example_cmd)
    example_cmd.add_argument("--quiet", "-q", action="store_true", help="no per-iteration progress")
    example_cmd.set_defaults(run=run)
