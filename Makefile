# Quick start: `make demo` (set up, then run the demo campaign) and `make test` (set up, then test).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup setup-test demo lint test test-fast bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

setup: $(VENV)/.installed
setup-test: $(VENV)/.installed-test

demo: setup
	$(BIN)/selfsup-grasp demo --out runs/demo

lint: setup-test
	$(BIN)/ruff check .

# Lint, then two test processes, one module to each at a time (module fixtures are made once).
test: lint
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# The fast lane: everything but the physics-heavy, training and subprocess tests (marked slow).
test-fast: setup-test
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not slow"

bench: setup
	$(BIN)/selfsup-grasp bench sim
	$(BIN)/selfsup-grasp bench collect

clean:
	rm -rf $(VENV) runs/demo
