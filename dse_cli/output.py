"""What every command shares: exit codes, the JSON writer, the progress line, the closing line."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from service.status import Status

EXIT_OK = 0  # success; for design and submit --wait: verified gains
EXIT_NOT_FOUND = 1  # the design ran and ended without verified gains
EXIT_INVALID = 2  # invalid input, or a request the service refused (4xx)
EXIT_UNAVAILABLE = 3  # the service is unreachable or failed (5xx), or --timeout passed
EXIT_INTERRUPTED = 130

# What a user can change when a design ends without gains.
OUTCOME_HINTS = {
    "not_found": "raise options.max_iterations, try the other options.start, or strengthen the problem, as the"
    " trilemma says: more sensing at a node (rows of its C) or another edge; `dse analyze` names the essential"
    " nodes and the redundant edges",
    "lmi_infeasible": "with options.lyapunov 'block_diagonal' try 'auto' or 'full'; otherwise strengthen a node's"
    " sensing or add an edge",
    "solver_failed": "dse tried the formulations listed in the history; scale A and C to moderate magnitudes, try"
    " the other options.start, or strengthen the problem (a sensor or an edge) so that it is better conditioned",
    "not_detectable": "add a sensor that sees the named mode at a node of the named component, or an edge into that"
    " component from a node that sees it; `dse analyze` lists the source components",
    Status.FAILED: "the run itself raised or its worker died; submit again, and if it repeats the server's log has"
    " the details",
    Status.CANCELLED: "submit again to run it",
}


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


def ending(status: str, outcome: str | None, message: str | None, error: str | None = None) -> tuple[int, str]:
    """The exit code of a finished design and the lines that say how it ended (a hint when there are no gains)."""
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
    hint = OUTCOME_HINTS.get(key)
    return EXIT_NOT_FOUND, line + (f"\nhint: {hint}" if hint else "")
