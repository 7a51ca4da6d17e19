# The two set-up commands of the README:
#   make demo   creates .venv, installs tclflex with its learned forecasters, runs the main job on the bundled
#               data (no storage for all zones, then the best controller on zone 1, one seed, written to
#               results/demo)
#   make test   creates .venv, installs the development extras, runs lint (with the import contracts of
#               pyproject.toml), type check, the docs site (mkdocs build --strict) and tests (two workers)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint typecheck docs docs-serve pytest bench mutation mutation-kernels mutation-qp clean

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

# mutation testing of the core (pyproject's [tool.mutmut]; the closed loop's mutants alone take about an hour
# and a half on 2 cores): the scores per module and the survivors that tests/mutation_equivalent.txt does not explain (exit 1
# while there are any). Numba's workqueue threads: mutmut forks a worker per mutant, and GNU OpenMP (numba's
# default here) ends with SIGTERM a process forked after its parent used it (the QP's parallel batch kernel).
mutation: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev,mutation]'
	rm -rf mutants
	NUMBA_THREADING_LAYER=workqueue $(BIN)/mutmut run
	$(BIN)/python scripts/mutation_report.py

# the numba kernels, which mutmut cannot reach, with cosmic-ray (cosmic-ray.toml) in a copy of the tree
mutation-kernels: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev,mutation]'
	rm -rf mutants/kernels
	$(BIN)/python scripts/mutation_kernels.py

# the QP's active-set kernel (cosmic-ray-qp.toml), its mutants run interpreted, two at a time (about 45 minutes)
mutation-qp: $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev,mutation]'
	rm -rf mutants/cosmic-ray-qp
	$(BIN)/python scripts/mutation_kernels.py --config cosmic-ray-qp.toml --equivalent tests/mutation_equivalent_qp.txt --workers 2

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache .hypothesis mutants
