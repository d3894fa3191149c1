# Two commands do everything on a fresh Debian machine (as root):
#   make demo   -- set up and run the main headless experiment
#   make test   -- set up and run the linter and the whole test suite
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint docs clean system-deps

# Debian packages the project needs (firmware toolchain, emulator, browser); installed only when missing.
system-deps:
	@bash scripts/system-deps.sh

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $(STAMP)

setup: system-deps $(STAMP)

demo: setup
	$(BIN)/falcon-twin demo

lint: $(STAMP)
	$(BIN)/ruff check falcon_twin tests experiments benchmarks

# The suite runs on every core (pytest-xdist; the slow tests start first, tests/conftest.py);
# `$(BIN)/python -m pytest -q` runs it in one process.
test: setup lint
	$(BIN)/python -m pytest -q -n auto --dist worksteal

# The documentation site (docs/, mkdocs.yml) into site/; `$(BIN)/mkdocs serve` previews it.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) results site .pytest_cache
