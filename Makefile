# Two entry points for a fresh machine: `make run` and `make test`.
# Each installs, on first use, exactly the versions locked in uv.lock into .venv; uv itself (pinned below)
# lives in .tools, made with the machine's Python.
PYTHON ?= python3
UV_VERSION := 0.13.15
TOOLS := .tools
UV := $(TOOLS)/bin/uv
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LATEST := .venv-latest

# uv uses the machine's Python and never downloads one; .venv is the project's environment.
export UV_PYTHON_DOWNLOADS := never
export UV_PROJECT_ENVIRONMENT := $(VENV)

.PHONY: run test docs test-latest lock example bench clean

$(UV):
	$(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)

# --locked: refuse to install when uv.lock no longer matches pyproject.toml (run `make lock`).
# --compile-bytecode: where PYTHONDONTWRITEBYTECODE=1 is set, nothing else caches it, and every process (a worker,
# a server, a command) would compile site-packages from source again (benchmarks/import_startup.py). The project
# is installed editable, so its own packages are compiled here too (0.05–0.1 s of CPU of a `dse design`); a module
# edited since is compiled from source again, as without it.
$(STAMP): uv.lock pyproject.toml Makefile | $(UV)
	$(UV) sync --locked --extra dev --python $(PYTHON) --compile-bytecode
	$(BIN)/python -m compileall -q dse_engine dse_cli service
	touch $(STAMP)

# The service on its embedded default (SQLite file dse.db, worker processes), on port 8000.
run: $(STAMP)
	$(BIN)/dse serve --host 127.0.0.1 --port 8000

# ruff, then the documentation site (a broken link, anchor or API reference fails), then the suite on one
# process per core, each module's tests on one of them (its servers and module fixtures are built once).
test: $(STAMP)
	$(BIN)/ruff check .
	$(MAKE) --no-print-directory docs
	$(BIN)/pytest -n auto --dist loadscope

# The documentation site, built into site/ (ignored by git) with --strict; it fetches nothing.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# Re-resolve uv.lock to the newest releases that pyproject.toml's ranges allow; commit it with a suite run on it.
lock: $(UV)
	$(UV) lock --upgrade --python $(PYTHON)

# The suite against the newest releases, in .venv-latest, without touching uv.lock or .venv.
test-latest: $(UV)
	$(UV) venv --quiet --python $(PYTHON) $(LATEST)
	$(UV) pip install --quiet --python $(LATEST)/bin/python --upgrade --compile-bytecode -e '.[dev]'
	$(UV) pip list --python $(LATEST)/bin/python | grep -Ei '^(clarabel|cvxpy|numpy|scipy|fastapi|sqlalchemy) '
	$(LATEST)/bin/ruff check .
	DSE_TEST_LATEST=1 $(LATEST)/bin/pytest -n auto --dist loadscope

example: $(STAMP)
	$(BIN)/dse example paper

bench: $(STAMP)
	$(BIN)/python benchmarks/design_benchmark.py

clean:
	rm -rf $(VENV) $(LATEST) $(TOOLS) site
