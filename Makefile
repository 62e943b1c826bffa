PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo demo-virtual test install install-test clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/python -m pip install -q -e .

install-test: $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[test]'

# The main job, sized to finish in minutes: Exp 2, closed loop, C40, one lap, on the full-FEM virtual
# rig (~2-3 min). The paper-scale run (all four trajectories, 10 laps) is `make demo-virtual`
# (about two hours on 2 cores, see README, Performance).
demo: install
	$(BIN)/softbot run exp2 --closed-loop --trajectory C40 --laps 1

demo-virtual: install
	$(BIN)/softbot run exp2 --closed-loop

test: install-test
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) build *.egg-info
