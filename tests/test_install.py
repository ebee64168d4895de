"""The environment the suite runs in is the locked one: `make test` installs exactly uv.lock.

`make test-latest` sets DSE_TEST_LATEST=1, runs on the newest releases instead and skips this check. And a fresh
machine needs no more than the README's first two commands: `make run` and `make test`, both Makefile targets that
install the locked environment themselves.
"""

from __future__ import annotations

import os
import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "uv.lock"
README = ROOT / "README.md"
MAKEFILE = ROOT / "Makefile"
SOLVER_STACK = ("clarabel", "cvxpy", "numpy", "scipy", "fastapi", "sqlalchemy", "pydantic", "networkx")


def locked_versions() -> dict[str, set[str]]:
    """Every version the lock names per package (a package can have one per range of Python versions)."""
    versions: dict[str, set[str]] = {}
    for package in tomllib.loads(LOCK.read_text())["package"]:
        versions.setdefault(package["name"], set()).add(package["version"])
    return versions


@pytest.mark.skipif(os.environ.get("DSE_TEST_LATEST") == "1", reason="make test-latest runs on the newest releases")
@pytest.mark.parametrize("name", SOLVER_STACK)
def test_the_installed_solver_stack_is_the_locked_one(name):
    locked = locked_versions()
    assert name in locked, f"uv.lock does not pin {name}"
    assert version(name) in locked[name], f"{name} {version(name)} is installed; uv.lock pins {sorted(locked[name])}"


def test_the_lock_pins_every_package_with_hashes():
    packages = tomllib.loads(LOCK.read_text())["package"]
    from_registry = [package for package in packages if "registry" in package.get("source", {})]
    assert len(from_registry) > 50, "uv.lock should pin the whole dependency set"

    def files(package: dict) -> list[dict]:
        return [*package.get("wheels", []), *([package["sdist"]] if "sdist" in package else [])]

    assert [package["name"] for package in from_registry if not files(package)] == []
    unhashed = [package["name"] for package in from_registry if not all("hash" in f for f in files(package))]
    assert unhashed == []


def makefile_target(name: str) -> tuple[list[str], list[str]]:
    """The prerequisites and the recipe lines of one Makefile target."""
    lines = MAKEFILE.read_text(encoding="utf-8").splitlines()
    start = next((k for k, line in enumerate(lines) if re.match(rf"{re.escape(name)}:(?!=)", line)), None)
    assert start is not None, f"the Makefile has no target {name!r}"
    prerequisites = lines[start].split(":", 1)[1].split("|")[0].split()
    recipe = []
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        recipe.append(line.strip())
    return prerequisites, recipe


def test_the_readme_is_a_page_that_starts_with_the_two_set_up_commands():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200, f"README.md has {len(text.splitlines())} lines; the manual is docs/"
    first_block = re.search(r"^```sh\n(?P<body>.*?)^```$", text, re.MULTILINE | re.DOTALL)
    assert first_block is not None, "README.md has no shell block"
    commands = [line.split("#")[0].strip() for line in first_block["body"].splitlines() if line.strip()]
    assert commands == ["make run", "make test"], f"README.md's first commands are {commands}"
    assert text.index("```") > text.index("dse designs distributed state observers"), "say what dse is first"


def test_make_run_and_make_test_install_the_locked_environment_first():
    stamp = ".venv/.installed"
    for target in ("run", "test"):
        prerequisites, _ = makefile_target(target)
        assert "$(STAMP)" in prerequisites, f"make {target} does not install the environment first"
    _, install = makefile_target("$(STAMP)")
    assert any("sync --locked" in line for line in install), f"{stamp} is not installed from uv.lock"
    assert any("--compile-bytecode" in line for line in install), f"{stamp} is installed without bytecode"


def test_the_installed_packages_carry_their_bytecode():
    # PYTHONDONTWRITEBYTECODE=1 (many containers and CI runners) means no process caches what it compiles: without
    # bytecode from the install, every worker, server and command compiles site-packages from source again.
    import importlib.util

    import cvxpy
    import fastapi

    import dse_engine.synthesis.design  # the project's own, installed editable: compiled by make as well

    for module in (cvxpy, fastapi, dse_engine.synthesis.design):
        cached = Path(importlib.util.cache_from_source(module.__file__))
        assert cached.exists(), f"{module.__name__} has no bytecode at {cached.name}: install with `make`"


def test_make_test_builds_the_documentation_strictly():
    _, test = makefile_target("test")
    _, docs = makefile_target("docs")
    assert any("docs" in line for line in test), "make test does not build the documentation site"
    assert any("mkdocs build --strict" in line for line in docs), "make docs does not build with --strict"


def test_the_readme_links_to_existing_files():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\((?!https?://)([^)#\s]+)", text)
    assert links, "README.md links to no documentation page"
    assert [link for link in links if not (ROOT / link).exists()] == []
