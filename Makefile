# The two commands a newcomer needs (README): `make demo` and `make test`.
VENV ?= .venv
HARNESS = $(VENV)/bin/harness
PYTEST_ARGS ?=

.PHONY: setup demo test test-slow doctor regression tables

setup:
	bash scripts/setup.sh

demo: setup
	$(HARNESS) run --suite smoke

test: setup
	$(VENV)/bin/python -m pytest $(PYTEST_ARGS)

test-slow: setup
	$(VENV)/bin/python -m pytest -m slow $(PYTEST_ARGS)

doctor: setup
	$(HARNESS) doctor

regression: setup
	bash scripts/ci_regression.sh

tables: setup
	$(HARNESS) tables --source paper
