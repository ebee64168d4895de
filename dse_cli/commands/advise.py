"""``dse advise``: which edge or sensor to add, and which may go — a study of many designs.

Locally the candidates run in a process pool over the cores; with ``--server`` they are
ordinary designs on the service's queue (``POST /studies``), and ``--wait`` follows them."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from dse_cli.inputs import NOISE_HELP, noise_value, option_choices, with_overrides
from dse_cli.output import EXIT_OK, EXIT_UNAVAILABLE, fail, write_json
from dse_cli.remote import client
from dse_engine.studies.wording import progress_line
from service.status import Status


def _changes(text: str) -> list[Any]:
    """``add-edge,add-sensor`` (dashes or underscores: the engine and the service take both), or a JSON list
    of explicit changes."""
    if text.lstrip().startswith("["):
        return json.loads(text)
    return [kind.strip() for kind in text.split(",") if kind.strip()]


def _closing(document: dict[str, Any]) -> int:
    print(document["summary"], file=sys.stderr)
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    changes = _changes(args.changes)
    if args.server is not None:
        return _remote(args, changes)
    from dse_engine import load_problem, study

    problem = with_overrides(args, load_problem(args.problem))  # --start and --noise
    progress = None if args.quiet else (lambda result, done: print(progress_line(result, done), file=sys.stderr))
    document = study(problem, changes, args.objective, workers=args.workers or os.cpu_count() or 1, on_result=progress)
    data = document.model_dump(mode="json")
    write_json(data, args.output)
    return _closing(data)


def _remote(args: argparse.Namespace, changes: list[Any]) -> int:
    problem = json.loads(Path(args.problem).read_text(encoding="utf-8"))
    if args.noise is not None:
        problem["options"] = {**problem.get("options", {}), "noise": noise_value(args.noise)}
    body = {
        "problem": problem,
        "changes": changes,
        "objective": args.objective,
    }
    with client(args) as dse:
        document = dse.submit_study(body, idempotency_key=args.idempotency_key)
        study_id = document["id"]
        print(f"study {study_id} {document['status']}: {dse.base_url}/studies/{study_id}", file=sys.stderr)
        if not args.wait:
            write_json(document, args.output)
            return EXIT_OK
        seen: set[int] = set()
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while True:
            document = dse.study(study_id)
            for result in document["results"]:
                if result["design_id"] not in seen and not args.quiet:
                    seen.add(result["design_id"])
                    progress = {"done": len(seen), "total": document["progress"]["total"]}
                    print(progress_line(result, progress), file=sys.stderr)  # the words of a local study
            if Status(document["status"]).is_final():
                break
            if deadline is not None and time.monotonic() >= deadline:
                return fail(f"study {study_id} has not finished within --timeout; it goes on", EXIT_UNAVAILABLE)
            time.sleep(args.poll)
    write_json(document, args.output)
    return _closing(document)


def add_command(commands: argparse._SubParsersAction) -> None:
    advise = commands.add_parser(
        "advise", help="which edge or sensor to add (or may go): one design per candidate change, ranked"
    )
    advise.add_argument("problem", help="problem document (JSON)")
    advise.add_argument(
        "--changes",
        required=True,
        help="kinds: add-edge, add-sensor, remove-edge, remove-sensor, punctual-edge, reliable-edge (comma-separated;"
        " add_edge and the like too),"
        " or a JSON list of changes",
    )
    advise.add_argument(
        "--objective",
        choices=option_choices("objective"),
        default="feasible",
        help="the designs' objective, and what ranks the candidates: the floors for feasible, ρ(S) for fastest, the MSE"
        " for min_variance",
    )
    advise.add_argument("--start", choices=option_choices("start"), help="override options.start of every design")
    advise.add_argument(
        "--noise",
        help=f"options.noise of every design: {NOISE_HELP}; candidates then report their information floor",
    )
    advise.add_argument("--workers", type=int, help="local processes (default: the number of cores)")
    advise.add_argument("--output", "-o", help="write the study document (STUDY.json) here")
    advise.add_argument("--quiet", "-q", action="store_true", help="no progress line per candidate")
    advise.add_argument("--server", help="run the study on the dse service at this URL (POST /studies)")
    advise.add_argument(
        "--api-key", default=os.environ.get("DSE_API_KEY"), help="API key of that service (default: $DSE_API_KEY)"
    )
    advise.add_argument("--wait", action="store_true", help="with --server: follow it until it has finished")
    advise.add_argument("--poll", type=float, default=1.0, help="seconds between polls (default 1)")
    advise.add_argument("--timeout", type=float, help="give up waiting after this many seconds (exit 3)")
    advise.add_argument("--idempotency-key", help="a retry with the same key and body returns the same study")
    advise.set_defaults(run=run)
