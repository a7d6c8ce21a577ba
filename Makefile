# The README's two commands: `make demo` and `make test`. Both set up .venv on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench clean

$(STAMP): pyproject.toml Makefile
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,canopen,fleet]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/dampwatch demo

# pytest-xdist: 3 workers on the 2-core machines, so that the tests that wait on sockets and
# timers (multicast, netns, the live bus) leave no core idle; loadfile keeps each file's tests
# (and module-scoped fixtures) on one worker; --no-loadscope-reorder keeps the order of
# tests/conftest.py (the longest files first).
XDIST := -n 3 --dist loadfile --no-loadscope-reorder

test: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST)

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST) -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check service tests
	$(BIN)/mypy --strict service

bench: $(STAMP)
	$(BIN)/python -m tests.bench.run_all

clean:
	rm -rf $(VENV) build *.egg-info
