# Two jobs, each from a fresh machine: `make demo` and `make test`; `make lint` checks style and types.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test test-fast lint bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[test,lint]'
	touch $@

demo: $(BIN)/.installed
	$(BIN)/hilgait demo

test: $(BIN)/.installed
	$(BIN)/python -m pytest -q

# Everything that does not walk in real time (no virtual rig, dry run, subprocess session, SIGKILL, Ray or pty): < 2 min on 2 cores.
test-fast: $(BIN)/.installed
	$(BIN)/python -m pytest -q -m "not realtime"

lint: $(BIN)/.installed
	$(BIN)/ruff check hilgait tests benchmarks
	$(BIN)/mypy

bench: $(BIN)/.installed
	$(BIN)/hilgait bench twin

clean:
	rm -rf $(VENV) .venv-pypot build *.egg-info
