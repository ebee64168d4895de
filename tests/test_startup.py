"""Starting ``dse`` and importing :mod:`dse_engine` load none of the numerics (cvxpy, scipy, matplotlib).

Each check runs in a fresh interpreter (this one has long imported them) and reads
``sys.modules`` there afterwards; ``benchmarks/cli_startup.py`` measures the time it saves.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import dse_engine
from dse_cli.output import EXIT_OK, EXIT_UNAVAILABLE
from dse_engine.io import plots

HEAVY = ("cvxpy", "scipy", "matplotlib")
UNREACHABLE = "http://127.0.0.1:9"  # the discard port: nothing listens there
ROOT = Path(__file__).resolve().parents[1]

# Runs a snippet that sets ``codes``, then prints the codes and the heavy modules loaded, as the last line.
PROLOGUE = """\
import json, sys

def run(argv):
    from dse_cli.main import main

    try:
        return main(argv)
    except SystemExit as done:  # --help
        return done.code

codes = {}
"""
EPILOGUE = f"""
heavy = sorted({{name.split(".")[0] for name in sys.modules}} & {set(HEAVY)!r})
print(json.dumps({{"codes": codes, "heavy": heavy}}))
"""


def fresh(snippet: str) -> tuple[dict[str, int], list[str], subprocess.CompletedProcess[str]]:
    """Run ``snippet`` in a new interpreter of this venv: its exit codes by name, the heavy modules it loaded."""
    code = PROLOGUE + textwrap.dedent(snippet) + EPILOGUE
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    return report["codes"], report["heavy"], done


def test_importing_dse_engine_loads_no_numerics():
    codes, heavy, _ = fresh("import dse_engine")
    assert codes == {}
    assert heavy == []


@pytest.mark.parametrize("argv", [["--help"], ["status", "--help"]], ids=" ".join)
def test_help_loads_no_numerics(argv):
    codes, heavy, done = fresh(f"codes['help'] = run({argv!r})")
    assert codes == {"help": EXIT_OK}
    assert "usage: dse" in done.stdout
    assert heavy == []


def test_every_command_help_loads_no_numerics():
    codes, heavy, _ = fresh("""
        import argparse
        from dse_cli.main import build_parser

        commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
        for name in commands.choices:
            codes[name] = run([name, "--help"])
    """)
    assert {"design", "status", "plot", "advise"} <= set(codes)
    assert set(codes.values()) == {EXIT_OK}
    assert heavy == []


def test_status_of_an_unreachable_service_fails_without_numerics():
    codes, heavy, done = fresh(f"codes['status'] = run(['status', '1', '--server', {UNREACHABLE!r}])")
    assert codes == {"status": EXIT_UNAVAILABLE}
    assert "cannot reach the dse service" in done.stderr
    assert heavy == []


def test_every_remote_command_runs_without_numerics(tmp_path):
    problem = tmp_path / "problem.json"
    problem.write_text(json.dumps(dse_engine.paper_document("gb")), encoding="utf-8")
    server = ["--server", UNREACHABLE]
    commands = {
        "submit": ["submit", str(problem), *server],
        "status": ["status", "1", *server],
        "gains": ["gains", "1", "--output", str(tmp_path / "gains.npz"), *server],
        "cancel": ["cancel", "1", *server],
        "designs": ["designs", *server],
        "history": ["history", "1", *server],
        "plot convergence": ["plot", "convergence", "--design", "1", "-o", str(tmp_path / "c.png"), *server],
        "plot errors": ["plot", "errors", "--design", "1", "-o", str(tmp_path / "e.svg"), *server],
        "advise": ["advise", str(problem), "--changes", "add-edge", *server],
    }
    codes, heavy, _ = fresh("".join(f"codes[{name!r}] = run({argv!r})\n" for name, argv in commands.items()))
    assert codes == dict.fromkeys(commands, EXIT_UNAVAILABLE)
    assert heavy == []


def test_the_facade_offers_every_public_name_from_its_submodule():
    assert set(dse_engine._SUBMODULE) == set(dse_engine.__all__)
    assert len(dse_engine.__all__) == len(set(dse_engine.__all__))
    for name in dse_engine.__all__:
        module = importlib.import_module(f"dse_engine.{dse_engine._SUBMODULE[name]}")
        assert getattr(dse_engine, name) is getattr(module, name), name
    assert set(dse_engine.__all__) <= set(dir(dse_engine))


def test_the_facade_still_gives_submodules_and_refuses_unknown_names():
    assert plots.error_plot is dse_engine.error_plot
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        dse_engine.not_a_name  # noqa: B018


# What a local design has no use for: the service's stack, its client's HTTP library, plotting, Dask, test tools,
# and networkx (the graph checks are scipy's).
NOT_FOR_A_LOCAL_DESIGN = (
    "httpx", "networkx", "matplotlib", "dask", "distributed", "fastapi", "starlette", "uvicorn", "sqlalchemy",
    "alembic", "schemathesis", "hypothesis", "pytest",
)  # fmt: skip


def test_a_local_design_loads_the_solver_and_nothing_of_the_service(tmp_path):
    problem, result = tmp_path / "gb.json", tmp_path / "result.json"
    problem.write_text(json.dumps(dse_engine.paper_document("gb")), encoding="utf-8")
    codes, heavy, done = fresh(f"""
        codes["design"] = run(["design", {str(problem)!r}, "-q", "-o", {str(result)!r}])
        print(json.dumps(sorted(sys.modules)))
    """)
    assert codes == {"design": EXIT_OK} and json.loads(result.read_text())["outcome"] == "feasible"
    assert heavy == ["cvxpy", "scipy"]
    loaded = json.loads(done.stdout.splitlines()[-2])
    assert sorted({name.split(".")[0] for name in loaded} & set(NOT_FOR_A_LOCAL_DESIGN)) == []
    assert [name for name in loaded if name.startswith("service.")] == ["service.status"]  # Status, an enum
