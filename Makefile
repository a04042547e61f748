# make demo: install the locked set into .venv if needed, then run the main job on the built-in world.
# make test: install the locked set into .venv if needed, then ruff and every test.
# make test-latest: every test again in a fresh .venv-latest, on the newest versions pip resolves today.
# make test-min: every test again in .venv-min, on the lowest versions pyproject allows.
# make lock: resolve the newest versions again into requirements.lock (exact, with hashes).
PYTHON ?= python3
comma := ,
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements.lock
MIN_VENV := .venv-min
MIN_STAMP := $(MIN_VENV)/.installed
LATEST_VENV := .venv-latest
# uv (Astral) writes the lock: one static binary, a resolver that forks per Python
# version and platform (--universal), hashes of every file; pip-tools rides on pip's
# internals and breaks when pip changes them.
LOCK_VENV := .venv-lock
UV_SPEC := uv>=0.9
EXTRAS := dev,robot,sweep

.PHONY: demo test test-min test-latest lock bench lint clean

$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $(STAMP)

$(LOCK_VENV)/bin/uv:
	test -x $(LOCK_VENV)/bin/python || $(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet '$(UV_SPEC)'

lock: $(LOCK_VENV)/bin/uv
	$(LOCK_VENV)/bin/uv pip compile pyproject.toml $(foreach e,$(subst $(comma), ,$(EXTRAS)),--extra $(e)) \
		--upgrade --universal --python-version 3.11 --generate-hashes --quiet \
		--custom-compile-command 'make lock' -o $(LOCK)

test-latest:
	rm -rf $(LATEST_VENV)
	$(PYTHON) -m venv $(LATEST_VENV)
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LATEST_VENV)/bin/python -m pip install --quiet --upgrade -e '.[$(EXTRAS)]'
	$(LATEST_VENV)/bin/python -m pip list --format=freeze > $(LATEST_VENV)/versions.txt
	$(LATEST_VENV)/bin/ruff check .
	$(LATEST_VENV)/bin/python -m pytest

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
	rm -rf $(VENV) $(MIN_VENV) $(LATEST_VENV) $(LOCK_VENV) runs .pytest_cache .ruff_cache
