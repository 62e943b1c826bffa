PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo demo-virtual test test-fast lint lint-checks install install-test campaign clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install -q -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'

# Exp 2, closed loop, C40, one lap, on the full-FEM virtual rig. The paper-scale run (all four
# trajectories, 10 laps) is `make demo-virtual`; docs/performance.md gives the wall times.
demo: install
	$(BIN)/softbot run exp2 --closed-loop --trajectory C40 --laps 1

demo-virtual: install
	$(BIN)/softbot run exp2 --closed-loop

# Lint, format check, types, the import-layer contract.
lint: install-test
	$(MAKE) --no-print-directory lint-checks

lint-checks:
	$(BIN)/ruff check softbot_cli tests scripts
	$(BIN)/ruff format --check softbot_cli tests scripts
	$(BIN)/mypy
	$(BIN)/lint-imports

# The suite on every core, one test file per worker (a file's fixtures are built once), after the
# compiled kernels are in their cache (scripts/warm_kernels.py: compiled once, not per process;
# the lint runs while they compile) and softbot's modules are byte-compiled (loaded by every
# process the suite starts, also where PYTHONDONTWRITEBYTECODE keeps imports from caching them).
test: install-test
	@$(BIN)/python -m compileall -q softbot_cli
	@$(BIN)/python scripts/warm_kernels.py & warm=$$!; \
	$(MAKE) --no-print-directory lint-checks; lint=$$?; \
	wait $$warm; warm=$$?; [ $$lint -eq 0 ] && [ $$warm -eq 0 ]
	$(BIN)/python -m pytest -q -n auto --dist loadfile --durations=25

# The inner loop: everything but the tests marked slow (under a minute).
test-fast: install-test
	$(BIN)/python -m pytest -q -n auto --dist loadfile -m "not slow"

# The paper-scale Experiments 1-3, open and closed loop, on the full-FEM virtual rig, two runs at a
# time; then the manifest (command, commit, sha256 of each log) and the summaries into docs/results/.
# Wall time: docs/performance.md. BACKEND=ray [ADDRESS=URL]: each experiment's trajectories go to a
# Ray cluster (`softbot run --backend ray`), one run per experiment and loop.
BACKEND ?= pool
ADDRESS ?=
campaign: install
	BACKEND=$(BACKEND) ADDRESS=$(ADDRESS) scripts/campaign-jobs.sh virtual 2 logs/virtual
	$(BIN)/python scripts/manifest.py logs/virtual --out docs/results/manifest.json --copy-summaries docs/results/summaries

clean:
	rm -rf $(VENV) build *.egg-info
