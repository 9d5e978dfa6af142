# Two entry points for a fresh machine: `make demo` and `make test`.
# Each creates .venv and installs what it needs on first use.
# `make test` runs every test not marked slow (those of the staged data are
# skipped when it is not found; about 2 minutes); `make test-slow` runs the
# tests marked slow (more than a few seconds each; CI runs both);
# `make test-all` runs every test and stops when the staged data is missing; `make lint` runs flake8 (setup.cfg);
# `make docs` installs Sphinx (the docs extra) and builds docs/_build/html, warnings as errors;
# `make reproduce` re-scores the benchmark checkpoints (fetching those not in
# the tree, benchmarks/artifacts.json).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# The CPU build of torch; an unpinned torch pulls a multi-GB CUDA build.
TORCH := torch==2.13.0
METATRA_DATA ?= $(wildcard $(abspath ../shared/data))
export METATRA_DATA

.PHONY: install demo test test-slow test-all lint docs reproduce clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q $(TORCH)
	$(BIN)/pip install -q -e '.[test]'
	touch $@

install: $(BIN)/.installed

demo: install
	$(BIN)/metatra-pyg demo --out reports/demo

test: install
	$(BIN)/python -m pytest -m "not slow"

test-slow: install
	$(BIN)/python -m pytest -m slow

test-all: install
	@test -n "$(METATRA_DATA)" || { echo 'make test-all: the staged data' \
	    'is not found; set METATRA_DATA' >&2; exit 1; }
	$(BIN)/python -m pytest

$(BIN)/flake8: | $(BIN)/.installed
	$(BIN)/pip install -q flake8

lint: $(BIN)/flake8
	$(BIN)/flake8 metatra_pyg tests benchmarks examples docs

$(BIN)/.docs-installed: $(BIN)/.installed pyproject.toml
	$(BIN)/pip install -q -e '.[docs]'
	touch $@

docs: $(BIN)/.docs-installed
	$(BIN)/python -m sphinx -W --keep-going -q -b html docs docs/_build/html

# Re-scores every committed benchmark checkpoint (benchmarks/README.md).
reproduce: install
	$(BIN)/python -m benchmarks.reproduce --fetch

clean:
	rm -rf $(VENV) reports docs/_build docs/_generated
