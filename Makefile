# Two entry points for a fresh machine: `make run` and `make test`.
# Each creates the virtual environment it needs on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test example bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The service on its embedded default (SQLite file dse.db, worker processes), on port 8000.
run: $(STAMP)
	$(BIN)/dse serve --host 127.0.0.1 --port 8000

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest

example: $(STAMP)
	$(BIN)/dse example paper

bench: $(STAMP)
	$(BIN)/python benchmarks/design_benchmark.py

clean:
	rm -rf $(VENV)
