# Two commands on a fresh clone: `make demo` and `make test`. Only python3 and make are needed.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= out
export MUJOCO_GL ?= egl

.PHONY: demo test install lint wheel-check bench experiment clean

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

test: lint wheel-check
	$(BIN)/python -m pytest -q

# What `pip install .` gives a user: build the wheel, install it (dependencies from pip's cache)
# into a fresh venv, and from a folder outside the checkout check its data and run hs-robot
# (handshakes, the emulator with servo verify against it; see tests/check_install.py).
# build/ goes first: setuptools would ship stale files left in it. The venv gets no pip of its
# own (ensurepip takes seconds); .venv's pip installs into it with --python.
WHEEL_DIR := $(OUT)/wheel
WHEEL_VENV := $(OUT)/wheel-venv
wheel-check: $(BIN)/python
	rm -rf build $(WHEEL_DIR) $(WHEEL_VENV)
	$(BIN)/python -m pip wheel --quiet --no-deps --wheel-dir $(WHEEL_DIR) .
	$(PYTHON) -m venv --without-pip $(WHEEL_VENV)
	$(BIN)/python -m pip --python $(WHEEL_VENV)/bin/python install --quiet --no-compile \
	  $(WHEEL_DIR)/hs_robot-*.whl
	cd "$${TMPDIR:-/tmp}" && env -u HS_ROBOT_DATA \
	  $(abspath $(WHEEL_VENV))/bin/python $(CURDIR)/tests/check_install.py $(CURDIR)

bench: $(VENV)/.installed
	mkdir -p $(OUT)
	$(BIN)/hs-robot bench controllers --json $(OUT)/bench_controllers.json
	$(BIN)/hs-robot bench handshake --json $(OUT)/bench_handshake.json
	$(BIN)/hs-robot bench twin --json $(OUT)/bench_twin.json
	$(BIN)/hs-robot bench bus --json $(OUT)/bench_bus.json
	$(BIN)/hs-robot bench teleop --json $(OUT)/bench_teleop.json
	$(BIN)/hs-robot bench hil --json $(OUT)/bench_hil.json

experiment: $(VENV)/.installed
	$(BIN)/hs-robot experiment paper --out $(OUT)/experiment --twin-images

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
