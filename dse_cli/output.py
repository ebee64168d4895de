"""What every command shares: exit codes, the JSON writer, the progress line, the closing line."""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from service.status import Status

EXIT_OK = 0  # success; for design and submit --wait: verified gains
EXIT_NOT_FOUND = 1  # the design ran and ended without verified gains
EXIT_INVALID = 2  # invalid input, or a request the service refused (4xx)
EXIT_UNAVAILABLE = 3  # the service is unreachable or failed (5xx), or --timeout passed
EXIT_INTERRUPTED = 130

STRENGTHEN = (
    "strengthen the problem, as the trilemma says: more sensing at a node (rows of its C) or another edge;"
    " `dse analyze` names the essential nodes and the redundant edges"
)
ALGORITHM_1_PROGRAMS = ("lmi_start", "ccl")

# What a user can change when a design ends without gains, whatever the options (the others: outcome_hint).
OUTCOME_HINTS = {
    "not_detectable": "add a sensor that sees the named mode at a node of the named component, or an edge into that"
    " component from a node that sees it; `dse analyze` lists the source components",
    Status.FAILED: "the run itself raised or its worker died; submit again, and if it repeats the server's log has"
    " the details",
    Status.CANCELLED: "submit again to run it",
}


def outcome_hint(key: str, options: Mapping[str, Any] | None = None, programs: Sequence[str] = ()) -> str | None:
    """What the user can change after an ending without gains, given the options they ran with (the problem
    document's ``options``) and the programs of the history: only what those options can take (options.start
    and options.max_iterations where Algorithm 1 ran, a full Q only where a design can ask for it, never the
    options the user already has)."""
    if key in OUTCOME_HINTS:
        return OUTCOME_HINTS[key]
    options = options or {}
    lossy, rate = options.get("link_loss") is not None, options.get("rate")
    objective, lyapunov = options.get("objective", "feasible"), options.get("lyapunov", "auto")
    algorithm_1 = any(program in ALGORITHM_1_PROGRAMS for program in programs)
    other_start = "block_diagonal" if options.get("start") == "lmi" else "lmi"
    changes: list[str] = []
    if key == "not_found":
        if algorithm_1:
            changes += ["raise options.max_iterations", f"try options.start '{other_start}'"]
        if rate is not None and not lossy and not algorithm_1:
            # the message names a missing sensor only when the rate floor, which no gains beat, is at the rate
            return "raise options.rate to the best rate the message says is certified, or act on what it says"
        if rate is not None:
            changes.append("raise options.rate to the best rate the message says is certified")
        if lossy:
            changes.append("lower options.link_loss")
    elif key == "lmi_infeasible":
        if lossy:
            changes.append("lower options.link_loss (its programs have a block-diagonal Q only)")
        elif objective == "feasible" and rate is None and lyapunov in ("block_diagonal", "factor_width"):
            more = "'block_diagonal', 'auto' or 'full'" if lyapunov == "factor_width" else "'auto' or 'full'"
            changes.append(f"try options.lyapunov {more} (a full Q: Algorithm 1, where the network is small enough)")
        elif objective != "feasible" or rate is not None:
            changes.append(
                "objective 'feasible' without options.rate runs Algorithm 1 (a full Q, less conservative) where the"
                " network is small enough"
            )
    elif key == "solver_failed":
        changes.append("dse tried the formulations listed in the history; scale A and C to moderate magnitudes")
        if algorithm_1:
            changes.append(f"try options.start '{other_start}'")
    else:
        return None
    return ", ".join(changes) + (", or " if changes else "") + STRENGTHEN


def fail(message: str, code: int = EXIT_INVALID) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def write_json(data: dict[str, Any], output: str | None) -> None:
    text = json.dumps(data, indent=2, ensure_ascii=False) + "\n"
    if output:
        Path(output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)


def write_bytes(output: str, data: bytes) -> int:
    Path(output).write_bytes(data)
    print(f"wrote {output} ({len(data)} bytes)", file=sys.stderr)
    return EXIT_OK


def number(value: float | None, spec: str = ".4g") -> str:
    """``value`` formatted, or a dash for a figure that does not exist."""
    return "—" if value is None else format(value, spec)


def print_iteration(row: dict[str, Any]) -> None:
    """One history row on stderr, named as the API names its fields: ``index``, the program, its objective,
    ‖QP−I‖, ρ(S), whether the row's own Q meets the NMI, status, and the row's note.

    The NMI column judges that Q alone: λmax(SᵀQS−Q) < 0 means this Q already proves the row's gains
    stable. "not met" is no verdict on the design, which is the independent check of the closing line
    (a start's gains are often stable although its Q is not yet a Lyapunov matrix of them).
    """
    seconds, note = row.get("seconds"), row.get("note")
    print(
        f"index {row['index']:3d}  {row.get('program', 'ccl'):<14}"
        f" objective = {number(row['objective'], '.6g'):>10}"
        f"  ‖QP−I‖ = {number(row['complementarity_gap'], '.3e')}"
        f"  ρ(S) = {number(row['spectral_radius'], '.6f')}"
        f"  {_nmi(row['nmi_max_eigenvalue'], row['spectral_radius'])}  {row['solver_status']}"
        + (f"  {seconds:.2f} s" if seconds is not None else "")
        + (f"  ({note})" if note else ""),
        file=sys.stderr,
        flush=True,
    )


def _nmi(residual: float | None, radius: float | None) -> str:
    """The NMI column: whether the row's Q proves its gains stable, with λmax(SᵀQS−Q); a row without Q has none.

    The NMI is Q ≻ 0 and SᵀQS − Q ≺ 0; given the latter, Q ≻ 0 holds exactly when ρ(S) < 1 (Lyapunov).
    """
    if residual is None:
        return "NMI of Q: —      "
    verdict = "holds  " if residual < 0 and radius is not None and radius < 1 else "not met"
    return f"NMI of Q: {verdict} (λmax(SᵀQS−Q) = {residual:+.3e})"


def ending(
    status: str,
    outcome: str | None,
    message: str | None,
    error: str | None = None,
    options: Mapping[str, Any] | None = None,
    programs: Sequence[str] = (),
) -> tuple[int, str]:
    """The exit code of a finished design and the lines that say how it ended (a hint when there are no gains,
    :func:`outcome_hint` of the ``options`` it ran with and the ``programs`` of its history)."""
    ended = Status(status)
    if ended is Status.SUCCEEDED and outcome == "feasible":
        return EXIT_OK, f"feasible: {message}"
    if ended is Status.SUCCEEDED:
        line = f"{outcome}: {message}"
        key = outcome or ""
    elif ended is Status.FAILED:
        line, key = f"failed: {error}", ended
    else:
        line, key = f"cancelled: {message or 'the design was cancelled'}", Status.CANCELLED
    hint = outcome_hint(key, options, programs)
    return EXIT_NOT_FOUND, line + (f"\nhint: {hint}" if hint else "")
