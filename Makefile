# Quick start: `make demo` (main job on the simulator) and `make test` (lint, types, tests).
# Both bootstrap everything on first use: a .venv from pinned requirements and the colcon
# workspace in ros2_ws/. Nobody sources anything: bin/klsac-run sets the environment.
SHELL := /bin/bash
.DEFAULT_GOAL := help

# The torch wheel on local disk is for CPython 3.11; prefer it, fall back to python3.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
VPY := $(VENV)/bin/python
VENV_STAMP := $(VENV)/.installed-stamp
WS := ros2_ws
BUILD_STAMP := $(WS)/install/.build-stamp
PKG_SOURCES := $(shell find src -type f \( -name '*.py' -o -name 'package.xml' -o -name 'setup.cfg' \
	-o -name '*.yaml' -o -name '*.rviz' -o -name '*.cmake' -o -name '*.msg' -o -name '*.srv' -o -name '*.action' -o -name 'CMakeLists.txt' -o -path '*/assets/*' \
	-o -path '*/resource/*' \) 2>/dev/null)
MYPY_PATH := src/klsac_common:src/klsac_core:src/klsac_bench:src/klsac_ros:src/ur5_sim_bridge:src/perception
ENV_PATHS := PATH="$(abspath $(VENV))/bin:$$PATH" AMENT_PREFIX_PATH="$(abspath $(VENV))"

.PHONY: help venv build test lint typecheck pytest demo bench lock clean

help:
	@echo "make demo   - run the shipped KLSAC policy on the simulated UR5 (DEMO_ARGS=--retrain trains one first)"
	@echo "make test   - ruff + mypy + the test suite (bootstraps .venv and ros2_ws)"
	@echo "make bench  - run the benchmarks, writing benchmarks/results/"
	@echo "make build  - colcon build of src/ into ros2_ws/install"

venv: $(VENV_STAMP)
$(VENV_STAMP): requirements.txt requirements.lock
	@test -x "$(PYTHON)" || { echo "error: need Python 3.10-3.13 (set PYTHON=...)"; exit 1; }
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --disable-pip-version-check -q -r requirements.txt -c requirements.lock
	touch $@

build: $(BUILD_STAMP)
$(BUILD_STAMP): $(VENV_STAMP) $(PKG_SOURCES)
	cd $(WS) && $(ENV_PATHS) $(abspath $(VENV))/bin/colcon --log-base log build \
		--base-paths ../src --build-base build --install-base install \
		--event-handlers console_cohesion- console_stderr- status- summary+
	touch $@

lint: $(VENV_STAMP)
	$(VENV)/bin/ruff check src tests benchmarks bin

typecheck: $(VENV_STAMP)
	MYPYPATH=$(MYPY_PATH) $(VENV)/bin/mypy -p klsac_common -p klsac_core -p klsac_bench -p klsac_ros -p ur5_sim_bridge -p perception

# The suite runs in two phases: the tests not marked `serial` on PYTEST_WORKERS pytest-xdist
# workers (whole files per worker, one BLAS/torch thread each; every ROS graph on a domain
# id of its worker's own: tests/ros_domains.py), then the `serial` ones alone (they measure
# real time). Exit status 5 (a phase selected no test, e.g. with PYTEST_ARGS=tests/core)
# counts as success.
PYTEST_WORKERS ?= 2
pytest: $(BUILD_STAMP)
	@rc=0; \
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 $(VPY) -m pytest -n $(PYTEST_WORKERS) --dist loadfile \
		-m "not serial" $(PYTEST_ARGS) || { s=$$?; [ $$s -eq 5 ] || rc=$$s; }; \
	$(VPY) -m pytest -m serial $(PYTEST_ARGS) || { s=$$?; [ $$s -eq 5 ] || rc=$$s; }; \
	exit $$rc

test: lint typecheck pytest

demo: $(BUILD_STAMP)
	bin/klsac-run klsac_ros demo $(DEMO_ARGS)

bench: $(BUILD_STAMP)
	$(VPY) benchmarks/run_all.py

# Regenerate the full constraint set after changing requirements.txt.
lock: $(VENV_STAMP)
	$(VPY) -m pip freeze --exclude-editable > requirements.lock

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log
