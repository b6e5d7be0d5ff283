# One-step set-up: each target creates .venv when it is missing and installs what it needs.
#   make run        the core dependencies only (simulator, controllers, vision, telemetry)
#   make test       adds the `dev` extra (pytest, pytest-xdist, hypothesis, Ray, Gymnasium, SB3, ROS 2)
#   make test-fast  the same suite without the long regression runs (`-m "not slow"`)
# Each install has its own stamp, so `make test` after `make run` adds only the extras.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP_RUN := $(VENV)/.installed-run
STAMP_DEV := $(VENV)/.installed-dev
TASK ?= tasks/6_3_hybrid.toml
# Two workers: the machines this runs on have 2 cores (more would only contend for them).
# loadgroup keeps the tests that share an expensive module fixture (xdist_group) on one worker.
WORKERS ?= 2
PYTEST_ARGS ?=
PYTEST := MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup $(PYTEST_ARGS)

.PHONY: run test test-fast install install-run install-dev clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP_RUN): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e .
	touch $@

# dev includes the core: one pip run, and it counts as the run install too. Then tf2_msgs, which
# the index lacks, is built from vsrl/ros/interfaces (about 10 s; nothing to do if it imports).
$(STAMP_DEV): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m vsrl.ros build-interfaces
	touch $@ $(STAMP_RUN)

install-run: $(STAMP_RUN)
install-dev: $(STAMP_DEV)
install: install-dev

run: $(STAMP_RUN)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m vsrl.run $(TASK)

test: $(STAMP_DEV)
	$(PYTEST)

test-fast: $(STAMP_DEV)
	$(PYTEST) -m "not slow"

clean:
	rm -rf $(VENV) build *.egg-info
