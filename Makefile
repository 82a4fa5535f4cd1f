# Every target creates .venv on first use and installs what it needs; only Python is required.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-flight lint bench curriculum clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch 2.13.0 first: a CPU wheel of it is on disk; an open range could pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The flight extra (PyFlyt, pybullet) pins numpy < 2, so the 3D env gets a venv of its own.
FLIGHT_VENV := .venv-flight
FLIGHT_STAMP := $(FLIGHT_VENV)/.installed

$(FLIGHT_STAMP): pyproject.toml
	$(PYTHON) -m venv $(FLIGHT_VENV)
	$(FLIGHT_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(FLIGHT_VENV)/bin/python -m pip install --quiet torch==2.13.0
	$(FLIGHT_VENV)/bin/python -m pip install --quiet -e '.[flight]' pytest hypothesis
	touch $(FLIGHT_STAMP)

demo: $(STAMP)
	$(BIN)/uavtrack demo --out demo

# A second `make curriculum` continues (or just re-reports) the first instead of refusing.
curriculum: $(STAMP)
	if [ -f runs/curriculum-quick/curriculum.json ]; then \
		$(BIN)/uavtrack curriculum --resume runs/curriculum-quick; \
	else \
		$(BIN)/uavtrack curriculum --preset quick --out runs/curriculum-quick; \
	fi

# Everything CI checks (.ci/run): lint, types, the tests, and the 3D tests in their own venv.
test: $(STAMP) $(FLIGHT_STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy src
	$(BIN)/python -m pytest -q -n auto --dist loadfile
	$(FLIGHT_VENV)/bin/python -m pytest -q -m flight tests/env/test_flight3d.py

# Only the 3D tests (marker flight), in the flight venv; the main venv's pytest skips them.
test-flight: $(FLIGHT_STAMP)
	$(FLIGHT_VENV)/bin/python -m pytest -q -m flight tests/env/test_flight3d.py

# Each benchmark prints PASS/FAIL lines for its targets (and exits 1 on a FAIL); run all anyway.
bench: $(STAMP)
	-$(BIN)/python benchmarks/env_throughput.py
	-$(BIN)/python benchmarks/train_throughput.py
	-$(BIN)/python benchmarks/inference_latency.py

clean:
	rm -rf $(VENV) $(FLIGHT_VENV) demo runs
