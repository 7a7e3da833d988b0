# Two commands on a fresh clone: `make demo` and `make test`. Only python3 and make are needed.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out
export MUJOCO_GL ?= egl

.PHONY: demo test install lint bench experiment clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed

install: $(VENV)/.installed

demo: $(VENV)/.installed
	mkdir -p $(OUT)
	$(BIN)/hs-robot handshake --report $(OUT)/handshake.json --record $(OUT)/handshake.npz --plot $(OUT)/handshake.png

lint: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/mypy hs_robot

test: lint
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed
	mkdir -p $(OUT)
	$(BIN)/hs-robot bench controllers --json $(OUT)/bench_controllers.json
	$(BIN)/hs-robot bench handshake --json $(OUT)/bench_handshake.json
	$(BIN)/hs-robot bench twin --json $(OUT)/bench_twin.json
	$(BIN)/hs-robot bench bus --json $(OUT)/bench_bus.json

experiment: $(VENV)/.installed
	$(BIN)/hs-robot experiment paper --out $(OUT)/experiment --twin-images

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
