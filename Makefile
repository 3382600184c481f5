PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Every install takes its versions from the lock; `make lock` refreshes it, on purpose only.
LOCK := constraints.txt

.PHONY: demo test bench lock clean

$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c $(LOCK) -e '.[dev]'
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
	$(BIN)/python benchmarks/secure_cost.py
	$(BIN)/python benchmarks/lean_step.py

# The newest versions pyproject.toml allows, installed into a scratch venv and pinned. Review the
# diff, run `make test`, and commit both.
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet --upgrade pip
	.lock-venv/bin/pip install --quiet '.[dev,docs]'
	{ echo "# choreograph's lock (pip constraints) for \`make demo\`, \`make test\` and worker hosts; \`make lock\` rewrites it."; \
	  echo "# Written by make lock on $$(date -u +%F) ($$(.lock-venv/bin/python -V), $$(uname -s) $$(uname -m))."; \
	  .lock-venv/bin/pip freeze --all --exclude-editable | grep -v -i -e '^choreograph' -e '^pip==' -e ' @ '; } > $(LOCK)
	rm -rf .lock-venv build

clean:
	rm -rf $(VENV) runs .pytest_cache
