"""The environment the suite runs in is the locked one: `make test` installs exactly uv.lock.

`make test-latest` sets DSE_TEST_LATEST=1, runs on the newest releases instead and skips this check.
"""

from __future__ import annotations

import os
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

LOCK = Path(__file__).resolve().parents[1] / "uv.lock"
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
