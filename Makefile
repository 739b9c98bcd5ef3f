# hrc: the two commands a newcomer needs are `make demo` and `make test`.
# Both create .venv with python3 and install what they need on first use.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.hrc-installed

.PHONY: demo test lint typecheck unit vectors bench models clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

## demo: the whole system emulated end to end (no hardware, no network)
demo: $(STAMP)
	$(BIN)/hrc-robot demo

## test: lint, strict typing, golden vectors, then the test suite
test: lint typecheck vectors unit

lint: $(STAMP)
	$(BIN)/ruff check hrc tests

typecheck: $(STAMP)
	$(BIN)/mypy hrc

vectors: $(STAMP)
	$(BIN)/python -m hrc.wire.vectors --check protocol/vectors

unit: $(STAMP)
	$(BIN)/python -m pytest -q

## bench: the benchmarks whose figures docs/benchmarks.md quotes
bench: $(STAMP)
	$(BIN)/hrc-human bench framing --seconds 120 --json docs/bench-framing.json

## models: rebuild the bundled models (hrc/models) from synthetic demonstrations
models: $(STAMP)
	$(BIN)/hrc-robot build-models --out hrc/models --check

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis
