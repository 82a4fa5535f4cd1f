# Every target creates .venv on first use and installs what it needs; only Python is required.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench curriculum clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch 2.13.0 first: a CPU wheel of it is on disk; an open range could pull a multi-GB CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/uavtrack demo --out demo

# A second `make curriculum` continues (or just re-reports) the first instead of refusing.
curriculum: $(STAMP)
	if [ -f runs/curriculum-quick/curriculum.json ]; then \
		$(BIN)/uavtrack curriculum --resume runs/curriculum-quick; \
	else \
		$(BIN)/uavtrack curriculum --preset quick --out runs/curriculum-quick; \
	fi

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy src
	$(BIN)/python -m pytest -q

# Each benchmark prints PASS/FAIL lines for its targets (and exits 1 on a FAIL); run all anyway.
bench: $(STAMP)
	-$(BIN)/python benchmarks/env_throughput.py
	-$(BIN)/python benchmarks/train_throughput.py
	-$(BIN)/python benchmarks/inference_latency.py

clean:
	rm -rf $(VENV) demo runs
