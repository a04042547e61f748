# make demo: install into .venv if needed, then run the main job on the built-in world.
# make test: install into .venv if needed, then ruff and every test.
# make test-min: every test again in .venv-min, on the lowest versions pyproject allows.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
MIN_VENV := .venv-min
MIN_STAMP := $(MIN_VENV)/.installed

.PHONY: demo test test-min bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,robot,sweep]'
	touch $(STAMP)

$(MIN_STAMP): pyproject.toml .ci/minimum.txt
	test -x $(MIN_VENV)/bin/python || $(PYTHON) -m venv $(MIN_VENV)
	$(MIN_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(MIN_VENV)/bin/python -m pip install --quiet -c .ci/minimum.txt -e '.[dev,robot,sweep]'
	touch $(MIN_STAMP)

demo: $(STAMP)
	$(BIN)/topo-nav demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

test-min: $(MIN_STAMP)
	$(MIN_VENV)/bin/ruff check .
	$(MIN_VENV)/bin/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Every benchmark, one after another (they time themselves: run nothing else meanwhile).
# Each rewrites its own section of BENCHMARKS.md. About an hour on 2 cores.
BENCHES := homing outliers render vision_homing real_pairs localise follow logging

bench: $(STAMP)
	set -e; for b in $(BENCHES); do $(BIN)/python tools/bench_$$b.py; done

clean:
	rm -rf $(VENV) $(MIN_VENV) runs .pytest_cache .ruff_cache
