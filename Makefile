# One-command entry points. `make demo` and `make test` set everything up first
# (idempotent: the venv is rebuilt only when requirements.txt changes, the
# packages reinstalled only when src/ changes).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
NNMPC := $(VENV)/bin/nnmpc
STAMPS := $(VENV)/.stamps
SRC_FILES := $(shell find src -type f -not -path '*/__pycache__/*' -not -name '*.pyc' 2>/dev/null)

# DDS discovery stays on this machine unless the caller chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))

MODELS := src/nnmpc_controller/nnmpc_controller/models
TRAIN_DATA := bags/train

.PHONY: setup demo test bench colcon clean data model models

setup: $(STAMPS)/packages

$(STAMPS)/requirements: requirements.txt
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt 2> >(grep -v 'is ignored: it is neither' >&2)
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/packages: $(STAMPS)/requirements $(SRC_FILES)
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation --force-reinstall \
		src/quad_sim src/traj_gen src/nnmpc_controller 2> >(grep -v 'is ignored: it is neither' >&2)
	@rm -rf src/*/build src/*/*.egg-info
	@touch $@

demo: setup
	$(NNMPC) fly --trajectory rd1 --controller nnmpc --duration 30 --bag bags/demo.mcap --metrics bags/demo.metrics.json
	$(NNMPC) report bags/demo.mcap --out bags/demo_report

test: setup
	$(PY) -m pytest tests

bench: setup
	$(NNMPC) bench --out bags/bench.json
	$(NNMPC) bench controllers --out bags/bench_controllers.json

# The shipped neural ODE models, regenerated from scratch (collect about 8 min, each model 12 min, 2 cores).
$(TRAIN_DATA)/collect.json:
	$(MAKE) setup
	$(NNMPC) collect --out $(TRAIN_DATA) --flights 24 --seed 0

data: $(TRAIN_DATA)/collect.json

model: setup data
	$(NNMPC) train --data $(TRAIN_DATA) --out $(MODELS)/default --structure graybox --window 51

models: model
	$(NNMPC) train --data $(TRAIN_DATA) --out $(MODELS)/graybox-l151 --structure graybox --window 151
	$(NNMPC) train --data $(TRAIN_DATA) --out $(MODELS)/blackbox-l51 --structure blackbox --window 51

# The same packages built by colcon into ros2_ws/{build,install,log}.
colcon: setup
	cd ros2_ws && ../$(VENV)/bin/colcon build --base-paths ../src

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache
