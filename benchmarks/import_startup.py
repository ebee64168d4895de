"""Time a fresh process that loads what a design needs (the engine's design stack, cvxpy, scipy, matplotlib,
and the service's FastAPI and SQLAlchemy), as every worker process, server and local ``dse`` command does.

    python benchmarks/import_startup.py            # best and median of 5 fresh processes
    python benchmarks/import_startup.py --runs 9

Where ``PYTHONDONTWRITEBYTECODE=1`` is set (many containers and CI runners), Python never writes the bytecode
it compiles, so a site-packages installed without it is compiled from source by every process; ``make`` installs
with ``uv sync --compile-bytecode``. The table says how many compiled files site-packages holds, so that two
runs (before and after compiling) can be compared on one machine.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

STACK = "import cvxpy, scipy.signal, fastapi, sqlalchemy, matplotlib; import dse_engine.synthesis.design"


def seconds(runs: int) -> list[float]:
    timings = []
    for _ in range(runs):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", STACK], check=True)
        timings.append(time.perf_counter() - started)
    return timings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    runs = parser.parse_args().runs
    site = Path(sysconfig.get_paths()["purelib"])
    compiled = sum(1 for _ in site.rglob("*.pyc"))
    timings = seconds(runs)
    print(f"site-packages: {site} ({compiled} compiled files)")
    print(
        f"import of the design stack, {runs} fresh processes: best {min(timings):.2f} s,"
        f" median {statistics.median(timings):.2f} s"
    )


if __name__ == "__main__":
    main()
