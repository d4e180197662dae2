# Two entry points for a fresh machine (Python 3.11 + pip): `make demo` and `make test`.
# Both create or reuse the virtual environment in .venv by themselves.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
DEMO_TERRAIN ?= terrains/flat.json

.PHONY: demo test test-fast lint install dev clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(VENV)/.installed $@

install: $(VENV)/.installed
dev: $(VENV)/.installed-dev

demo: $(VENV)/.installed
	$(BIN)/gaitplan plan $(DEMO_TERRAIN) -o out/demo_plan.json

test: $(VENV)/.installed-dev
	$(BIN)/python -m pytest -q

# the edit loop: everything but the tests marked slow (tests/conftest.py lists them); about 2 min on 2 cores
test-fast: $(VENV)/.installed-dev
	$(BIN)/python -m pytest -q -m "not slow"

lint: $(VENV)/.installed-dev
	$(BIN)/ruff check planner api tests
	$(BIN)/mypy

clean:
	rm -rf $(VENV) out
