PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/choreograph run experiments/quickstart.yaml

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/cma_throughput.py
	$(BIN)/python benchmarks/ppo_throughput.py
	$(BIN)/python benchmarks/checkpoint_cost.py
	$(BIN)/python benchmarks/dashboard_cost.py
	$(BIN)/python benchmarks/wire_cost.py
	$(BIN)/python benchmarks/imitate_step.py

clean:
	rm -rf $(VENV) runs .pytest_cache
