# Two entry points for a fresh CPU machine (see README): `make demo` and `make test`.
# Both first run scripts/setup.sh, which is idempotent and caches the mmcv wheel.
# STACK picks the stack scripts/setup.sh builds and the targets use (README "Installation"):
# `make test-fast STACK=openmmlab-2.1` sets up and tests .venv-openmmlab-2.1; a VENV named
# .venv-<stack> selects that stack too (`make test-fast VENV=.venv-openmmlab-2.1`).
ifdef STACK
VENV ?= $(if $(filter default,$(STACK)),.venv,.venv-$(STACK))
else
VENV ?= .venv
STACK := $(or $(patsubst .venv-%,%,$(filter .venv-%,$(notdir $(VENV)))),default)
endif
PYTEST_ARGS ?=
# Test workers (pytest-xdist): the machines have 2 cores; TEST_WORKERS=0 runs in one process.
TEST_WORKERS ?= 2
# Whole test modules to a worker: a module's fixtures (a trained run, a README's commands) are
# then made once, not once in each worker that gets one of its tests. In the order of
# tests/conftest.py (modules with slow end-to-end runs first), not by number of tests.
XDIST = -n $(TEST_WORKERS) --dist loadscope --no-loadscope-reorder

.PHONY: setup demo test test-fast test-fast-openmmlab-2.1 lint format

setup:
	T2R_STACK=$(STACK) T2R_VENV=$(abspath $(VENV)) bash scripts/setup.sh

demo: setup
	$(VENV)/bin/t2r demo

test: setup
	$(VENV)/bin/python -m pytest tests $(XDIST) $(PYTEST_ARGS)

# Everything but the end-to-end runs marked slow.
test-fast: setup
	$(VENV)/bin/python -m pytest tests -m "not slow" $(XDIST) $(PYTEST_ARGS)

# The fast tests on the openmmlab-2.1 stack (Python 3.10, torch 2.1, numpy 1.26, transformers 4).
test-fast-openmmlab-2.1:
	$(MAKE) test-fast STACK=openmmlab-2.1 VENV=.venv-openmmlab-2.1

# The linter and the formatter check (rules in pyproject.toml [tool.ruff]); CI runs it first.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# Apply ruff's safe fixes (import order, ...) and the formatter.
format: setup
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .
