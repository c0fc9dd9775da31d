# Two entry points for a fresh CPU machine (see README): `make demo` and `make test`.
# Both first run scripts/setup.sh, which is idempotent and caches the mmcv wheel.
VENV ?= .venv
PYTEST_ARGS ?=

.PHONY: setup demo test test-fast

setup:
	bash scripts/setup.sh

demo: setup
	$(VENV)/bin/t2r demo

test: setup
	$(VENV)/bin/python -m pytest tests $(PYTEST_ARGS)

# Everything but the end-to-end runs marked slow.
test-fast: setup
	$(VENV)/bin/python -m pytest tests -m "not slow" $(PYTEST_ARGS)
