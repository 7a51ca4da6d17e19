# The two set-up commands of the README:
#   make demo   creates .venv, installs tclflex with its learned forecasters, runs the main job on the bundled
#               data (no storage for all zones, then the best controller on zone 1, one seed, written to
#               results/demo)
#   make test   creates .venv, installs the development extras, runs lint (with the import contracts of
#               pyproject.toml), type check, the docs site (mkdocs build --strict) and tests (two workers)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint typecheck docs docs-serve pytest bench mutation clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --quiet pip

demo: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[forecast]'
	$(BIN)/tclflex evaluate --zone all --policy none --protocol full-year
	$(BIN)/tclflex run --zone 1 --seeds 1 --out results/demo --resume

test: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(MAKE) lint typecheck docs pytest

lint:
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts
	$(BIN)/lint-imports --no-logo --no-cache

typecheck:
	$(BIN)/mypy

docs:
	$(BIN)/mkdocs build --strict --quiet

docs-serve:
	$(BIN)/mkdocs serve

pytest:
	$(BIN)/pytest -n 2 --dist loadfile --durations=20

bench: $(BIN)/python
	$(BIN)/python benchmarks/bench_simulator.py
	$(BIN)/python benchmarks/bench_qp.py
	$(BIN)/python benchmarks/bench_scheme.py

# mutation testing of the core (pyproject's [tool.mutmut]; about 17 minutes on 2 cores): the scores per module
# and the survivors that tests/mutation_equivalent.txt does not explain (exit 1 while there are any)
mutation: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev,mutation]'
	rm -rf mutants
	$(BIN)/mutmut run
	$(BIN)/python scripts/mutation_report.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis mutants
