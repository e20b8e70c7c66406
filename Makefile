# ballplate: `make demo` runs the simulated rig, `make test` the whole suite.
# Both run `setup` first; setup is idempotent and quiet.
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
.DEFAULT_GOAL := help

ROOT := $(abspath .)
VENV := $(ROOT)/.venv
NATIVE_ROS := $(wildcard /opt/ros/jazzy/setup.bash)
# On a native Jazzy install the venv must share the system interpreter and see
# /opt/ros's Python packages; otherwise the ROS wheels go into the venv.
ifeq ($(NATIVE_ROS),)
PYTHON ?= python3
VENV_FLAGS :=
ROS_REQUIREMENTS := requirements-ros.txt
else
PYTHON ?= /usr/bin/python3
VENV_FLAGS := --system-site-packages
ROS_REQUIREMENTS :=
endif
ENV := source $(ROOT)/env.sh
VENV_STAMP := $(VENV)/.requirements-stamp
BUILD_STAMP := ros2_ws/install/.build-stamp
BUILD_INPUTS := $(wildcard src/*/package.xml src/*/setup.py src/*/setup.cfg config/*.yaml \
                  src/*/launch/*.launch.py src/*/resource/*)

SCENARIO ?= circle
CONTROLLER ?= consecutive
# sim: lockstep simulation; emulated: the same graph through the serial driver and the
# device emulator on a pty, in real time; simavr: the same, with the compiled firmware
# on a simulated ATmega328P behind the pty.
RIG ?= sim
# A rig's parameters file on top of config/ballplate.yaml (RIG=sim), e.g. the
# config/rig.yaml that `identify --from-bag` writes.
RIG_PARAMS ?=
# LIVE=1: serve the run to Foxglove while it goes (docs/live.md); the simulated rig
# then keeps the wall clock's pace.
LIVE ?=
DEMO_MODULE_sim := demo
DEMO_MODULE_emulated := emulated_demo --device emulator
DEMO_MODULE_simavr := emulated_demo --device simavr

.PHONY: help setup build demo test lint bench clean lock firmware flash mutation mutation-report

help:
	@echo "make demo   - simulated rig tracks the paper's circle; writes runs/<timestamp>/"
	@echo "make demo LIVE=1 - the same at the wall clock's pace, served to Foxglove (docs/live.md)"
	@echo "make test   - lint + unit + integration tests"
	@echo "make bench  - benchmarks (results go to docs/benchmarks.md by hand)"
	@echo "make bench QUICK=1 - the robustness table on 100 plants of Ξ"
	@echo "make mutation - mutation testing of the pure modules and the firmware's C (resumes)"
	@echo "make mutation-report - the mutation scores and the live mutants"
	@echo "make firmware - Arduino Uno firmware (installs gcc-avr, simavr when missing)"
	@echo "make flash PORT=/dev/ttyACM0 - upload the firmware with avrdude"
	@echo "make setup  - venv + colcon build (run automatically by demo/test)"
	@echo "make lock   - re-pin the transitive dependency set into constraints.txt"

setup: $(VENV_STAMP) $(BUILD_STAMP)

# constraints.txt pins the whole transitive set (regenerate it with `make lock`),
# so a fresh clone installs exactly the versions the suite was run with.
$(VENV_STAMP): requirements.txt constraints.txt $(ROS_REQUIREMENTS)
	@echo "setup: creating $(VENV) and installing pinned requirements"
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV_FLAGS) $(VENV)
	@$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check \
	    $(addprefix -r ,requirements.txt $(ROS_REQUIREMENTS)) -c constraints.txt \
	    > $(VENV)/pip.log 2>&1 \
	    || { cat $(VENV)/pip.log; echo "setup: pip install failed (log above)"; exit 1; }
	@$(VENV)/bin/python -c "import numpy, scipy, yaml, serial, mcap, rclpy" 2>$(VENV)/import.log \
	    || { cat $(VENV)/import.log; \
	         echo "setup: the Python dependencies or rclpy do not import (above)"; exit 1; }
	@touch $@

# --symlink-install: edits to the Python sources take effect without a rebuild;
# only a change to package metadata (entry points, data files) needs one.
$(BUILD_STAMP): $(VENV_STAMP) $(BUILD_INPUTS)
	@echo "setup: colcon build (log in ros2_ws/log/latest_build)"
	@$(ENV) && cd ros2_ws && colcon build --symlink-install --base-paths ../src \
	    > /dev/null 2> build.err || { cat build.err; rm -f build.err; exit 1; }
	@rm -f ros2_ws/build.err
	@touch $@

build:
	@rm -f $(BUILD_STAMP)
	@$(MAKE) --no-print-directory $(BUILD_STAMP)

demo: setup $(if $(filter simavr,$(RIG)),firmware)
	@test -n "$(DEMO_MODULE_$(RIG))" || { echo "make demo: RIG must be sim, emulated or simavr"; exit 2; }
	@$(ENV) && python -m ballplate_bringup.$(DEMO_MODULE_$(RIG)) --scenario $(SCENARIO) \
	    --controller $(CONTROLLER) $(if $(RIG_PARAMS),--rig-params $(RIG_PARAMS)) \
	    $(if $(LIVE),--live)

lint: setup
	@$(ENV) && ruff check .

# Tests that keep no wall-clock pace share every core in one session (pytest-xdist):
# the integration tests of lockstep graphs and one-shot processes first, so that the
# longest of them start early, then the unit tests, which fill the cores as they
# finish. Those marked realtime (a rig in real time, wall-clock rates) run after them,
# two at a time: the emulated rig keeps the wall clock's pace beside another such test
# and two busy loops. Those marked alone need a core to themselves for it (the
# firmware emulated cycle by cycle in simavr, the soak's whole graph): they run last,
# one at a time.
# The slowest are listed at the end of each part, where the time goes.
test: setup firmware
	@$(MAKE) --no-print-directory -C firmware check
	@$(ENV) && ruff check . && python -m pytest -n auto --dist loadgroup -m "not realtime" \
	        --durations=10 tests/integration tests/unit tests/tools \
	    && python -m pytest -n 2 -m "realtime and not alone" --durations=10 tests/integration \
	    && python -m pytest -m alone --durations=10 tests/integration

# The bridge firmware: toolchain, ELF + HEX with its size check, the simavr harness.
firmware:
	@$(MAKE) --no-print-directory -C firmware all

PORT ?= /dev/ttyACM0
flash:
	@$(MAKE) --no-print-directory -C firmware flash PORT=$(PORT)

# QUICK=1: only the robustness table, on 100 plants of Ξ (prints; writes nothing).
# The full run needs the firmware: the simavr benches run it.
bench: setup $(if $(QUICK),,firmware)
	@$(ENV) && if [ -n "$(QUICK)" ]; then python bench/bench_robustness.py --quick; \
	    else for b in bench/bench_*.py; do echo "== $$b"; python $$b; done; fi

# Mutation testing (docs/testing.md): mutmut on the pure modules with the unit tests,
# tools/mutate_c.py on the firmware's host-tested C. Hours on 2 cores the first time;
# both keep their results under build/ and firmware/build/, so a run that was stopped
# resumes. MODULE=metrics limits the Python part to the modules whose name matches.
MUTATION_STAMP := $(VENV)/.mutation-stamp
$(MUTATION_STAMP): requirements-mutation.txt constraints.txt $(VENV_STAMP)
	@$(VENV)/bin/python -m pip install --quiet --disable-pip-version-check \
	    -r requirements-mutation.txt -c constraints.txt
	@touch $@

mutation: setup firmware $(MUTATION_STAMP)
	@$(ENV) && python tools/mutation.py run $(addprefix --module ,$(MODULE)) \
	    && { python tools/mutate_c.py || [ $$? = 1 ]; } \
	    && $(MAKE) --no-print-directory mutation-report

mutation-report: $(MUTATION_STAMP)
	@$(ENV) && status=0 && { python tools/mutation.py report --survivors || status=$$?; } \
	    && python tools/mutate_c.py --summary && exit $$status

# Re-pin the transitive set after changing requirements*.txt (wheel install only).
lock: $(VENV_STAMP)
	@$(VENV)/bin/python -m pip freeze --exclude-editable --disable-pip-version-check \
	    | grep -v "^-e " > constraints.txt
	@echo "lock: constraints.txt pins $$(wc -l < constraints.txt) packages"

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log runs
