# rhnc: `make demo` and `make test` set everything up in .venv on a fresh machine.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test lint bench install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/rhnc demo -o out/demo

# Lint, format check and type check, then the tests.
lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/mypy

test: lint
	$(BIN)/python -m pytest

bench: $(STAMP)
	for b in foundation minjerk icub nmpc scaling deploy faults peers track robots browser sweep joint_train joint; do $(BIN)/python benchmarks/bench_$$b.py || exit 1; done

clean:
	rm -rf out build *.egg-info src/*.egg-info .pytest_cache
