# The two commands a newcomer needs (README): `make demo` and `make test`.
VENV ?= .venv
HARNESS = $(VENV)/bin/harness
PYTEST_ARGS ?=

.PHONY: setup demo test test-slow doctor regression tables bench

setup:
	bash scripts/setup.sh

# Every method of the main simulation table side by side, at ci size (README: about 10 min from an empty cache).
demo: setup
	$(HARNESS) run --suite simulation --profile demo --executor process --workers 2 --out results/runs/demo

test: setup
	$(VENV)/bin/lint-imports
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

test-slow: setup
	$(VENV)/bin/python -m pytest -m slow $(PYTEST_ARGS)

doctor: setup
	$(HARNESS) doctor

# The ci runs against their references, then the mutation tests that need their trained parts (cached),
# and the simulation ci run under injected faults and a SIGKILL (tests/test_fault_run.py, on the same parts).
regression: setup
	$(HARNESS) regression
	$(VENV)/bin/python -m pytest -m regression -q -p no:cacheprovider tests/test_mutation.py tests/test_protocol.py \
		tests/test_fault_run.py

tables: setup
	$(HARNESS) tables --source paper

# The speed and memory benchmarks (benchmarks/run_all.py): figures to results/benchmarks/latest.json and README.
bench: setup
	$(VENV)/bin/python benchmarks/run_all.py --readme README.md
