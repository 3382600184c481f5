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

# Each benchmark also writes its figures to $(RESULTS); plots.py draws docs/performance.md's plots from them.
RESULTS := benchmarks/results
BENCHMARKS := dispatch_rtt soak scale cma_throughput ppo_throughput lean_step checkpoint_cost dashboard_cost \
	wire_cost imitate_step secure_cost mpc_speed dagger_expert dagger_labels ars_reference ppo_reference

bench: $(STAMP)
	$(BIN)/pip install --quiet -c $(LOCK) -e '.[dev,docs,bench]'
	mkdir -p $(RESULTS)
	for name in $(BENCHMARKS); do $(BIN)/python benchmarks/$$name.py --json $(RESULTS)/$$name.json || exit 1; done
	$(BIN)/python benchmarks/plots.py $(RESULTS) docs

# The newest versions pyproject.toml allows, installed into a scratch venv and pinned. Review the
# diff, run `make test`, and commit both.
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet --upgrade pip
	.lock-venv/bin/pip install --quiet '.[dev,docs,bench]'
	{ echo "# choreograph's lock (pip constraints) for \`make demo\`, \`make test\` and worker hosts; \`make lock\` rewrites it."; \
	  echo "# Written by make lock on $$(date -u +%F) ($$(.lock-venv/bin/python -V), $$(uname -s) $$(uname -m))."; \
	  .lock-venv/bin/pip freeze --all --exclude-editable | grep -v -i -e '^choreograph' -e '^pip==' -e ' @ '; } > $(LOCK)
	rm -rf .lock-venv build

clean:
	rm -rf $(VENV) runs .pytest_cache
