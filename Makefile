# The two commands the README promises: `make demo` and `make test`.
# Both create .venv on first use and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/gcs-bezier demo

# pytest exits 5 when it collected no test: treat that as a failure, like any other non-zero.
# Three pytest workers on a 2-core machine (one more than the cores, at most three): the flight
# tests mostly wait on sim time (with two workers the suite used about 40% of both cores),
# and the suite's stall-free clock (sitl_mock/stall_free_clock.py) makes a flight that waits for
# a CPU slow down rather than stray. A worker that runs out of tests takes some of another's
# (worksteal), so that no long flight is left to run alone at the end.
JOBS ?= $(shell $(PYTHON) -c "import os; print(min(3, (os.cpu_count() or 1) + 1))")
test: $(STAMP)
	$(BIN)/ruff check gcs_bezier sitl_mock tests scripts
	$(BIN)/python -m mypy
	$(BIN)/python -m pytest -q -n $(JOBS) --dist worksteal

# Every method and constraint strategy on the paper's examples and random fleets of 2 to 500
# drones, in one process: writes its section of docs/benchmarks.md and the pictures in
# docs/img/ (the ipopt baseline needs the bench extra, installed here).
bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[bench]'
	$(BIN)/python scripts/bench_all.py

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis out
