# Set-up is part of every target: a fresh clone needs only Python 3.11+ and pip.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out/demo

.PHONY: demo test test-slow test-thorough bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

## demo: simulate the default scene, write events + ground truth + preview, estimate flow
demo: $(STAMP)
	$(BIN)/tsmsim demo --output-dir $(OUT)

## test: the test suite (fast, derandomised hypothesis profile)
test: $(STAMP)
	$(BIN)/python -m pytest -q

## test-slow: only the slow end-to-end tests (marked thorough) that `make test` leaves out
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m thorough

## test-thorough: every test, with many more hypothesis examples
test-thorough: $(STAMP)
	TSMSIM_HYPOTHESIS_PROFILE=thorough $(BIN)/python -m pytest -q

## bench: the benchmark scripts, figures printed
bench: $(STAMP)
	for f in benchmarks/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
