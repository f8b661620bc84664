# Two commands do all the set-up: `make demo` and `make test` (see README.md).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench paper clean docker-test soak conformance

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Reinstall when the project's metadata changes.
$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/companion demo --out out/demo

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/pytest -n 2 --dist loadgroup

# Build the Dockerfile with podman on a local Debian base and run the demo in it (slow, needs apt).
docker-test:
	bash scripts/docker-test.sh

# The speed budget, one run on this machine: bench/results.json and a goal/measured table (~6 min).
bench: $(STAMP)
	$(BIN)/python bench/bench_core.py
	$(BIN)/python bench/bench_predictive.py
	$(BIN)/python bench/bench_estimator.py
	$(BIN)/python bench/bench_stream.py
	$(BIN)/python bench/bench_app.py

# The plant against the real SITL recordings: docs/plant.md's table and figures (about a minute).
conformance: $(STAMP)
	$(BIN)/python -m sim_bridge.conformance

# 30 minutes simulated with random manoeuvres and injected faults (a few minutes of wall time).
soak: $(STAMP)
	$(BIN)/python bench/soak.py --sim-s 1800 --out bench/soak_results.json

clean:
	rm -rf $(VENV) out build *.egg-info .pytest_cache .ruff_cache .hypothesis
