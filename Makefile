# Two commands on a fresh machine: `make demo` (a landing against the stub, summary and plot)
# and `make test` (lint, types, every test). Each creates the virtual environment it needs.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-dev

.PHONY: demo test lint types pytest docker-check bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch first and pinned: the CPU build. An unpinned torch would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,train]'
	touch $@

AUTOPILOT ?= px4
demo: $(STAMP)
	$(BIN)/python scripts/demo_flight.py --out out/demo --autopilot $(AUTOPILOT)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/hadolint Dockerfile

types: $(STAMP)
	$(BIN)/mypy

# The tests run side by side in pytest-xdist workers (one per core; PYTEST_WORKERS=0: in this
# process, one at a time). The flights are real time and mostly wait, each on its own ports and
# system ids, so two cores take about half the time (docs/BENCHMARKS.md, "The test suite").
PYTEST_WORKERS ?= auto
pytest: $(STAMP)
	$(BIN)/pytest -n $(PYTEST_WORKERS) --dist worksteal

test: lint types pytest

# The Docker image's install steps, exercised without a Docker engine: a runtime-only venv
# (no torch, no pymavlink) must install and start the entrypoint.
docker-check:
	rm -rf build/runtime-venv
	$(PYTHON) -m venv build/runtime-venv
	build/runtime-venv/bin/python -m pip install --quiet --no-cache-dir .
	build/runtime-venv/bin/flightapp --version
	! build/runtime-venv/bin/python -c "import torch" 2>/dev/null
	# the packaged detector network is in the wheel and runs on onnxruntime alone
	cd build && runtime-venv/bin/python -c "from flightapp.vision.learned_detector import \
	    LearnedDetector; LearnedDetector.load()"
	# the land path imports without torch or the simulator, and refuses a bad config with 2
	build/runtime-venv/bin/flightapp land --config configs/boat.yaml \
	    --set mission.control_rate_hz=1; test $$? -eq 2

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_render.py

clean:
	rm -rf $(VENV) build out .pytest_cache .mypy_cache .ruff_cache
