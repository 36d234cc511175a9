# Two jobs, each from a fresh machine: `make demo` and `make test`; `make lint` checks style and types.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# bash for `time`: each test target ends with the suite's wall and CPU time (user + sys, its subprocesses included).
SHELL := bash
# pytest-xdist: the suite over 2 processes; an idle one takes tests from a busy one (long ones first: tests/conftest.py).
# One BLAS thread a process: with a test process per core, OpenBLAS's own threads only spin against the other one
# (bo's GP fits took 1.7x their wall time in CPU; docs/benchmarks.md, "Test suite").
TEST_WORKERS ?= 2
PYTEST := OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal

.PHONY: demo test test-fast test-loaded lint bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[test,lint]'
	touch $@

demo: $(BIN)/.installed
	$(BIN)/hilgait demo

# pypot's own venv (tests/pypot_venv.py: a peer Dynamixel library, a test client of the virtual bus) is set up here, before
# the timed run, like this venv; a test builds it itself when pytest runs alone.
test: $(BIN)/.installed
	$(BIN)/python tests/pypot_venv.py
	time $(PYTEST) --durations=20

# The inner loop: everything that does not walk in real time (`realtime`: no virtual rig process, real-time dry run, SIGKILL, Ray
# or pty terminal; dry runs on simulated time are in) and takes no more than ~4 s of CPU (`slow`: twin fits, bo's statistical runs,
# doc rehearsals); `make test` runs both. The goal: under 2 minutes on 2 cores (docs/benchmarks.md, "Test suite").
test-fast: $(BIN)/.installed
	time $(PYTEST) -m "not realtime and not slow"

# The whole suite with two CPU-bound processes beside it, as on a busy CI runner: it must pass at any host load.
test-loaded: $(BIN)/.installed
	$(BIN)/python tests/pypot_venv.py
	@$(BIN)/python -c "while True: pass" & hog1=$$!; $(BIN)/python -c "while True: pass" & hog2=$$!; \
	trap 'kill $$hog1 $$hog2 2>/dev/null' EXIT INT TERM; \
	echo "two CPU hogs running (pids $$hog1 $$hog2)"; time $(PYTEST)

lint: $(BIN)/.installed
	$(BIN)/ruff check hilgait tests benchmarks
	$(BIN)/mypy

bench: $(BIN)/.installed
	$(BIN)/hilgait bench twin

clean:
	rm -rf $(VENV) .venv-pypot build *.egg-info
