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

FG_CLIENT := tests/foxglove_client
MODELS := src/nnmpc_controller/nnmpc_controller/models
TRAIN_DATA := bags/train

.PHONY: setup demo lint format test test-fast bench experiment soak colcon clean data model models model-hummingbird \
	model-hummingbird-graybox sweep-hummingbird

setup: $(STAMPS)/packages $(FG_CLIENT)/node_modules/.package-lock.json

$(STAMPS)/requirements: requirements.txt
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt 2> >(grep -v 'is ignored: it is neither' >&2)
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/packages: $(STAMPS)/requirements $(SRC_FILES)
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation --force-reinstall \
		src/quad_common src/quad_sim src/traj_gen src/nnmpc_controller 2> >(grep -v 'is ignored: it is neither' >&2)
	@rm -rf src/*/build src/*/*.egg-info
	@touch $@

# The Node client of the Foxglove WebSocket protocol (tests and benchmark), exactly as its lock file pins it.
$(FG_CLIENT)/node_modules/.package-lock.json: $(FG_CLIENT)/package.json $(FG_CLIENT)/package-lock.json
	npm ci --prefix $(FG_CLIENT) --no-audit --no-fund --loglevel=error
	@touch $@

demo: setup
	$(NNMPC) fly --trajectory rd1 --controller nnmpc --duration 30 --bag bags/demo.mcap --metrics bags/demo.metrics.json
	$(NNMPC) report bags/demo.mcap --out bags/demo_report

# ruff (lint and format check) and mypy (strict on the rclpy-free core; see pyproject.toml).
lint: setup
	$(VENV)/bin/ruff check src tests
	$(VENV)/bin/ruff format --check src tests
	$(VENV)/bin/mypy

format: setup
	$(VENV)/bin/ruff check --fix src tests
	$(VENV)/bin/ruff format src tests

# Everything, lint first (CI fails on a lint or type error). `make test-fast` leaves out the graph flights and
# the slow in-process experiments (markers in pytest.ini).
test: setup lint
	$(PY) -m pytest tests --durations=15

test-fast: setup
	$(PY) -m pytest tests -m "not graph and not slow"

bench: setup
	$(NNMPC) bench --out bags/bench.json
	$(NNMPC) bench controllers --out bags/bench_controllers.json
	$(NNMPC) bench viz --viewer $(CURDIR)/$(FG_CLIENT)/client.mjs --out bags/bench_viz.json
	$(NNMPC) bench scale --out bags/bench_scale.json

# The paper's experiments (issue 6): results in bags/paper/, and the README's generated Results block
# with its figures in docs/results/. About 35 min on 2 cores (284 flights); `nnmpc experiment paper --quick` is the CI-sized run.
experiment: setup
	$(NNMPC) experiment paper --out bags/paper --readme README.md

# 30 simulated minutes with a fault every 60 s, plus a longer fuzzing run (issue 7); prints its figures.
soak: setup
	$(PY) tests/robustness/soak.py --bag bags/soak.mcap
	NNMPC_FUZZ_EXAMPLES=10000 $(PY) -m pytest -q tests/robustness/test_fuzz.py

# The shipped neural ODE models, regenerated from scratch (2 cores: a collect is 4 to 7 min, a model 12 min).
#   graybox-l51, graybox-l151, blackbox-l51: the 24 excitation flights of the geometric baseline (Case 2).
#   default: 12 flights with vertical excitation and three rounds of dataset aggregation (DAgger) on
#   top: each round, 12 flights are flown by the NNMPC with the previous model near the edge of its
#   envelope, and a model is trained on every flight so far (the last round by fine-tuning the one
#   before). `make model` runs the whole chain (about 80 min); intermediate models go to
#   bags/candidates/ (git-ignored).
CANDIDATES := bags/candidates
DAGGER_FLIGHTS := --flights 12 --controller nnmpc --v-max 10 14 --a-max 5 8 --f-max 0.25 --xy-span 10 --z-center 14 --z-amplitude 12
TRAIN_GRAYBOX := $(NNMPC) train --structure graybox --window 51
ROUND_DATA := $(TRAIN_DATA) bags/train_vertical bags/train_nnmpc bags/train_nnmpc2 bags/train_nnmpc3

$(TRAIN_DATA)/collect.json:
	$(MAKE) setup
	$(NNMPC) collect --out $(TRAIN_DATA) --flights 24 --seed 0

bags/train_vertical/collect.json:
	$(MAKE) setup
	$(NNMPC) collect --out bags/train_vertical --flights 12 --seed 100 --xy-span 12 --z-center 10 --z-amplitude 8

# Stamps in bags/, not the model files in src/: those are prerequisites of `setup`, which must
# never start a training run.
$(CANDIDATES)/graybox-l51.done: $(TRAIN_DATA)/collect.json
	$(TRAIN_GRAYBOX) --data $(TRAIN_DATA) --out $(MODELS)/graybox-l51
	@mkdir -p $(@D) && touch $@

bags/train_nnmpc/collect.json: $(CANDIDATES)/graybox-l51.done
	$(NNMPC) collect --out bags/train_nnmpc --seed 200 $(DAGGER_FLIGHTS) --model $(MODELS)/graybox-l51

$(CANDIDATES)/graybox-dagger1/model.json: bags/train_nnmpc/collect.json bags/train_vertical/collect.json
	$(TRAIN_GRAYBOX) --data $(wordlist 1,3,$(ROUND_DATA)) --out $(CANDIDATES)/graybox-dagger1

bags/train_nnmpc2/collect.json: $(CANDIDATES)/graybox-dagger1/model.json
	$(NNMPC) collect --out bags/train_nnmpc2 --seed 300 $(DAGGER_FLIGHTS) --model $(CANDIDATES)/graybox-dagger1

$(CANDIDATES)/graybox-dagger2/model.json: bags/train_nnmpc2/collect.json
	$(TRAIN_GRAYBOX) --data $(wordlist 1,4,$(ROUND_DATA)) --out $(CANDIDATES)/graybox-dagger2

bags/train_nnmpc3/collect.json: $(CANDIDATES)/graybox-dagger2/model.json
	$(NNMPC) collect --out bags/train_nnmpc3 --seed 400 $(DAGGER_FLIGHTS) --model $(CANDIDATES)/graybox-dagger2

# The last round fine-tunes the round-2 model on all 72 flights (the final window only, the whole budget;
# --resplit: the split drawn again over all 72, as the shipped model was trained).
$(CANDIDATES)/default.done: bags/train_nnmpc3/collect.json
	$(TRAIN_GRAYBOX) --init $(CANDIDATES)/graybox-dagger2 --resplit --curriculum --data $(ROUND_DATA) --out $(MODELS)/default
	@mkdir -p $(@D) && touch $@

data: $(TRAIN_DATA)/collect.json

model: setup $(CANDIDATES)/default.done

models: model
	$(NNMPC) train --data $(TRAIN_DATA) --out $(MODELS)/graybox-l151 --structure graybox --window 151
	$(NNMPC) train --data $(TRAIN_DATA) --out $(MODELS)/blackbox-l51 --structure blackbox --window 51

# The shipped model of RotorPy's Hummingbird on RotorPy's plant (issue "Learned MPC on RotorPy"), from
# nothing, about 90 min on 2 cores: 24 excitation flights of 60 s at 100 Hz flown by the geometric baseline
# (peaks up to 9.4 m/s and 51 deg, 11 min on 2 workers), a first model r0 (12 min), one round of dataset
# aggregation (12 flights flown by the NNMPC with r0, faster, 8 min) and r1 fine-tuned on all 36 (10 min;
# --resplit, as it was trained); then the flights of the regime r1 misses: 12 more NNMPC flights with r1
# (8 min), the circle at 7-8.5 m/s and the lemniscate at 9-10 m/s flown by the NNMPC with r1 through the
# graph, and the circle at 7-9 m/s and the lemniscate at 8-10 m/s flown by RotorPy's own controller (2 min);
# the shipped model, the residual structure trained from scratch on all 62 (20 min), and its open-loop errors on
# 4 held-out flights (seeds 900+, stored in its model.json). The models' input is each tick's mean thrust through
# the motor lag (README, "Learned MPC on RotorPy").
# `make sweep-hummingbird` then flies the README's speed sweep and its wind table (about 7 min).
HB := --vehicle hummingbird --plant rotorpy
HB_DATA := bags/train_hummingbird
HB_DAGGER := bags/train_hummingbird_nnmpc
HB_DAGGER2 := bags/train_hummingbird_nnmpc2
HB_SHAPES := bags/train_hummingbird_shapes
HB_SE3 := bags/train_hummingbird_se3
HB_HELDOUT := bags/heldout_hummingbird
HB_R0 := $(CANDIDATES)/hummingbird-r0
HB_R1 := $(CANDIDATES)/hummingbird-r1
HB_MODEL := $(MODELS)/hummingbird-rotorpy
HB_EXCITE := $(HB) --rate-hz 100 --duration 60 --v-max 8 20 --a-max 6 16 --workers 2
HB_FLY := $(HB) --rate-hz 100 --duration 30
HB_TUNE := --curriculum --vehicle hummingbird --stride 20 --max-minutes 10

$(HB_DATA)/collect.json:
	$(MAKE) setup
	$(NNMPC) collect --out $(HB_DATA) --flights 24 $(HB_EXCITE)

$(HB_HELDOUT)/collect.json:
	$(MAKE) setup
	$(NNMPC) collect --out $(HB_HELDOUT) --flights 4 --seed 900 $(HB_EXCITE)

$(HB_R0)/model.json: $(HB_DATA)/collect.json
	$(NNMPC) train --data $(HB_DATA) --out $(HB_R0) --vehicle hummingbird --stride 20 --max-minutes 12

$(HB_DAGGER)/collect.json: $(HB_R0)/model.json
	$(NNMPC) collect --out $(HB_DAGGER) --flights 12 --seed 200 --controller nnmpc --model $(HB_R0) \
		$(HB) --rate-hz 100 --duration 60 --v-max 10 20 --a-max 10 22 --workers 2

$(HB_R1)/model.json: $(HB_DAGGER)/collect.json
	$(NNMPC) train --init $(HB_R0) --resplit $(HB_TUNE) --data $(HB_DATA) $(HB_DAGGER) --out $(HB_R1)

$(HB_DAGGER2)/collect.json: $(HB_R1)/model.json
	$(NNMPC) collect --out $(HB_DAGGER2) --flights 12 --seed 300 --controller nnmpc --model $(HB_R1) \
		$(HB) --rate-hz 100 --duration 60 --v-max 12 24 --a-max 12 26 --workers 2

$(HB_SHAPES)/done: $(HB_R1)/model.json
	for s in circle:7.0 circle:7.5 circle:8.0 circle:8.5 lemniscate:9.0 lemniscate:10.0; do \
		$(NNMPC) fly $(HB_FLY) --model $(HB_R1) --trajectory $${s%:*} --param traj_gen:speed:=$${s#*:} \
			--bag $(HB_SHAPES)/$${s%:*}_$${s#*:}.mcap || exit 1; done
	@touch $@

$(HB_SE3)/done:
	$(MAKE) setup
	for s in circle:7.0 circle:7.5 circle:8.0 circle:8.5 circle:9.0 lemniscate:8.0 lemniscate:9.0 lemniscate:10.0; do \
		$(NNMPC) fly $(HB_FLY) --controller rotorpy-se3 --trajectory $${s%:*} --param traj_gen:speed:=$${s#*:} \
			--bag $(HB_SE3)/$${s%:*}_$${s#*:}.mcap || exit 1; done
	@touch $@

HB_ALL := $(HB_DATA) $(HB_DAGGER) $(HB_DAGGER2) $(HB_SHAPES) $(HB_SE3)
HB_GRAYBOX := $(CANDIDATES)/hummingbird-graybox

# The shipped model: the residual structure (the rigid body known, the network learning the body-frame residual),
# trained from scratch on all 62 flights; the flights of the aggregation rounds were flown with graybox models.
$(CANDIDATES)/hummingbird-rotorpy.done: $(HB_DAGGER2)/collect.json $(HB_SHAPES)/done $(HB_SE3)/done $(HB_HELDOUT)/collect.json
	$(NNMPC) train --structure residual --vehicle hummingbird --stride 20 --max-minutes 20 --data $(HB_ALL) --out $(HB_MODEL)
	$(NNMPC) eval-model --model $(HB_MODEL) --data $(HB_HELDOUT) --out bags/eval_hummingbird --store
	@mkdir -p $(@D) && touch $@

model-hummingbird: setup $(CANDIDATES)/hummingbird-rotorpy.done

# The graybox model shipped before (r1 fine-tuned on all 62 flights), for the README's comparison (10 min).
$(HB_GRAYBOX)/model.json: $(HB_DAGGER2)/collect.json $(HB_SHAPES)/done $(HB_SE3)/done
	$(NNMPC) train --init $(HB_R1) $(HB_TUNE) --lr 4e-4 --lr-warmup-batches 160 --data $(HB_ALL) --out $(HB_GRAYBOX)

model-hummingbird-graybox: setup $(HB_GRAYBOX)/model.json

# The README's sweep with the shipped model: circle and lemniscate at 2-12 m/s, five controllers, then the
# same at 6 m/s in RotorPy's Dryden wind over 5 seeds. JSON, table and figure in docs/results/.
SWEEP_CONTROLLERS := --controllers nnmpc,mpc-oracle,nmpc-nominal,rotorpy-se3,geometric
sweep-hummingbird: setup
	$(NNMPC) bench controllers $(HB) --rate-hz 100 --speeds 2 4 6 8 10 12 --trajectories circle,lemniscate \
		--duration 12 --workers 2 $(SWEEP_CONTROLLERS) --out docs/results/sweep_hummingbird_nnmpc.json
	$(NNMPC) bench controllers $(HB) --rate-hz 100 --speeds 6 --trajectories circle --duration 12 --workers 2 \
		--wind dryden --seeds 0 1 2 3 4 $(SWEEP_CONTROLLERS) --out docs/results/sweep_hummingbird_wind.json

# The same packages built by colcon into ros2_ws/{build,install,log}.
colcon: setup
	cd ros2_ws && ../$(VENV)/bin/colcon build --base-paths ../src

clean:
	rm -rf $(VENV) ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache $(FG_CLIENT)/node_modules
