"""Time the start of the ``dse`` command line against ``python -c "import httpx"``; print a table.

    python benchmarks/cli_startup.py             # best of 7 fresh processes per command
    python benchmarks/cli_startup.py --runs 15

The issue's goal: ``dse --help`` and every remote command start within 2.5× of importing
httpx, which a remote command needs anyway; only the local commands load cvxpy, scipy and
matplotlib. Each figure is the best wall time of ``--runs`` fresh processes, the commands
taken in turn so that a shared machine's load falls on all of them alike. ``dse status``
asks a port nothing listens on, so it measures a remote command's whole start and its
error path (exit 3) without a server. ``dse example paper --write-dir`` writes three JSON
files and should cost no more than a remote command: it loads no solver.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

UNREACHABLE = "http://127.0.0.1:9"


def dse_command() -> list[str]:
    """The console script next to this interpreter, else the same entry point through ``-m``."""
    script = Path(sys.executable).parent / "dse"
    return [str(script)] if script.exists() else [sys.executable, "-m", "dse_cli.main"]


def commands() -> dict[str, list[str]]:
    dse = dse_command()
    return {
        'python -c "import httpx"': [sys.executable, "-c", "import httpx"],
        "dse --help": [*dse, "--help"],
        "dse status --help": [*dse, "status", "--help"],
        f"dse status 1 --server {UNREACHABLE}": [*dse, "status", "1", "--server", UNREACHABLE],
        "dse example paper --write-dir DIR": [*dse, "example", "paper", "--write-dir", tempfile.mkdtemp()],
        'python -c "import dse_engine"': [sys.executable, "-c", "import dse_engine"],
    }


def wall_time(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="fresh processes per command (default 7)")
    arguments = parser.parse_args()
    cases = commands()
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(arguments.runs):
        for name, command in cases.items():
            best[name] = min(best[name], wall_time(command))
    baseline = best['python -c "import httpx"']
    print(f"best of {arguments.runs} fresh processes, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(f"{'command':<45} {'seconds':>8} {'× httpx':>8}")
    for name, seconds in best.items():
        print(f"{name:<45} {seconds:8.3f} {seconds / baseline:8.2f}")


if __name__ == "__main__":
    main()
