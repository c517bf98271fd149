# fjr — make targets. Every target that starts rclpy keeps DDS on loopback by default.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv test test-unit test-graph stress lint format params typecheck docs demo bench soak stability-map baselines samplers hardware-study clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.txt
	$(BIN)/pip install -q --no-deps -e .
	$(BIN)/python -m fjr_bringup.warm
	touch $(STAMP)

# The fast tier (no ROS 2) first; the graph tier only when it passed.
test: venv
	$(BIN)/python -m pytest -q -m unit test
	$(BIN)/python -m pytest -q -m graph test

# The tests that start no ROS 2 (marker unit, set in test/conftest.py; -m graph: the others).
test-unit: venv
	$(BIN)/python -m pytest -q -m unit test

test-graph: venv
	$(BIN)/python -m pytest -q -m graph test

# The suite three times from a clean clone of HEAD, then once under a two-core CPU hog (slow).
stress:
	PY=$(PY) bash .ci/stress

# One hour of the real-time manager with fjr/SimPlant at 1 kHz, recorded (bench/soak.py; a
# benchmark, not part of `make test`): JSON per 5-minute window. SOAK_ARGS='--duration 180 --window 60'.
soak: venv
	$(BIN)/fjr domain -- $(BIN)/python -m bench.soak $(SOAK_ARGS)

# ruff (ruff.toml): the lint rules with import sorting, and the formatter's check.
lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Sorts the imports and formats the code in place (what `make lint` checks).
format: venv
	$(BIN)/ruff check --select I --fix .
	$(BIN)/ruff format .

# The typed parameter structs (*_gen.py) from the ParamSpec lists (test_param_struct checks).
params: venv
	$(BIN)/python -m fjr_params.gen

# mypy on the ROS-free packages (the files and exclusions are in mypy.ini).
typecheck: venv
	$(BIN)/mypy

# The reference pages of docs/ as HTML in build/docs (MkDocs --strict: broken links fail).
docs: venv
	$(BIN)/mkdocs build --strict --quiet

demo: venv
	$(BIN)/fjr demo

bench: venv
	$(BIN)/pip install -q -r bench/requirements.txt
	$(BIN)/python -m bench

# The stability map of docs/results.md: Sim 1 over rotor inertia J x control period eps x inductance L
# (72 runs of 20 s, no bags; resumable), reported, and its two heatmaps copied to docs/img.
STABILITY := runs/stability-map
STAB_GRID := --vary motor.rotor_inertia_kgm2=1e-5,2e-5,5e-5,1e-4,2e-4,4e-4 \
	  --vary control_period_s=0.0005,0.001,0.002,0.005 \
	  --vary motor.inductance_h=2.5e-4,1e-3,4e-3
stability-map: venv
	$(BIN)/fjr sweep sim1 --no-bag --out $(STABILITY) $(STAB_GRID)
	$(BIN)/fjr report $(STABILITY) --out $(STABILITY)/report --force > /dev/null
	cp $(STABILITY)/report/heatmap_chattering_steps_per_s.png docs/img/stability_chatter.png
	cp $(STABILITY)/report/heatmap_max_abs_error_rad.png docs/img/stability_max_error.png

# The comparison (docs/results.md) of the voltage law with the baselines: each controller tuned on
# Sim 1 (differential evolution, chatter penalised), Sims 1, 4 and 6 with the paper's gains
# and the baselines' tuning rule, the tuned gains on Sim 1, and a Monte-Carlo of +-20 % on the
# motor and link parameters, a grid over the sensors (encoder counts, velocities measured or
# by differences, angle noise); then one table (runs/baselines/summary.md) and the two figures
# of docs/results.md (joint 2 of the five Sim 1 runs; the voltage law's tuning convergence).
BASE := runs/baselines
MC := --sample motor.resistance_ohm=scale:0.8:1.2 --sample motor.inductance_h=scale:0.8:1.2 \
      --sample motor.back_emf_v_s_per_rad=scale:0.8:1.2 \
      --sample motor.rotor_inertia_kgm2=scale:0.8:1.2 \
      --sample motor.rotor_damping_nm_s_per_rad=scale:0.8:1.2 \
      --sample link.mass_kg=scale:0.8:1.2 --samples 40 --seed 1
SENSORS := --vary sensor.encoder_counts_per_rev=0,16384,4096 \
      --vary sensor.velocity=measured,difference --vary sensor.noise_rad=0,1e-4
baselines: venv
	set -e; for c in voltage cascade composite; do \
	  test -f $(BASE)/tune-$$c/tuned.yaml || $(BIN)/fjr tune sim1 --controller $$c --duration 5 \
	    --penalty chatter --sampler de --maxiter 15 --popsize 8 --quiet --out $(BASE)/tune-$$c; \
	  for s in sim1 sim4 sim6; do test -d $(BASE)/$$s-$$c || \
	    $(BIN)/fjr simulate $$s --controller $$c --quiet --out $(BASE)/$$s-$$c > /dev/null; done; \
	  test -d $(BASE)/tuned-$$c || $(BIN)/fjr simulate $(BASE)/tune-$$c/tuned.yaml --quiet \
	    --out $(BASE)/tuned-$$c > /dev/null; \
	  $(BIN)/fjr sweep sim1 --controller $$c $(MC) --no-bag --quiet --out $(BASE)/mc-$$c; \
	  $(BIN)/fjr sweep sim1 --controller $$c $(SENSORS) --no-bag --quiet \
	    --out $(BASE)/sensors-$$c; \
	done
	$(BIN)/python -m bench.baselines $(BASE) > $(BASE)/summary.md
	$(BIN)/fjr compare $(BASE)/sim1-voltage $(BASE)/sim1-cascade $(BASE)/sim1-composite \
	  $(BASE)/tuned-voltage $(BASE)/tuned-composite --joint joint2 --out $(BASE)/compare \
	  --force > /dev/null
	cp $(BASE)/compare/compare_tracking_error_joint2.png docs/img/baselines_tracking_joint2.png
	cp $(BASE)/tune-voltage/convergence.png docs/img/tune_voltage_convergence.png
	cat $(BASE)/summary.md

# The sampler comparison of docs/results.md (12 tunings of 120 trials; resumable), its table
# and docs/img/tune_samplers.png.
SAMPLERS := runs/samplers
samplers: venv
	$(BIN)/python -m bench.samplers $(SAMPLERS) docs/img/tune_samplers.png

# The hardware-law study (docs/hardware_law.md): the paper's law, the hardware law (sim1_hardware)
# and the composite baseline against encoder resolution, noise and velocity source (20 runs of
# 20 s each), against latency (bench/hardware_study.py, 27 runs), irregular sample intervals
# (the latency emulator with drops: 20 runs of 10 s), and the stability map for the
# hardware law (with ideal and with realistic sensors); tables in $(HW)/summary.md, figures
# docs/img/hardware_*.png. Resumable (each sweep resumes, the latency runs are kept).
HW := runs/hardware-study
HW_SENSORS := --vary sensor.encoder_counts_per_rev=4096,16384,65536,262144,1048576 \
	  --vary sensor.noise_rad=0,1e-4 --vary sensor.velocity=measured,difference
IDEAL := --set sensor.encoder_counts_per_rev=0 --set sensor.noise_rad=0 --set sensor.velocity=measured
hardware-study: venv
	$(BIN)/fjr sweep sim1 $(HW_SENSORS) --no-bag --quiet --out $(HW)/sensors-paper
	$(BIN)/fjr sweep sim1_hardware $(HW_SENSORS) --no-bag --quiet --out $(HW)/sensors-hardware
	$(BIN)/fjr sweep sim1 --controller composite $(HW_SENSORS) --no-bag --quiet \
	  --out $(HW)/sensors-composite
	test -f $(HW)/latency.json || $(BIN)/python -m bench.hardware_study latency $(HW)
	$(BIN)/fjr sweep sim1 $(STAB_GRID) --no-bag --quiet --out $(HW)/stability-paper
	$(BIN)/fjr sweep sim1_hardware $(IDEAL) $(STAB_GRID) --no-bag --quiet \
	  --out $(HW)/stability-hardware-ideal-sensors
	$(BIN)/fjr sweep sim1_hardware $(STAB_GRID) --no-bag --quiet --out $(HW)/stability-hardware
	$(BIN)/fjr sweep sim1 --set sensor.encoder_counts_per_rev=16384 --set sensor.noise_rad=1e-4 \
	  --set sensor.velocity=difference $(STAB_GRID) --no-bag --quiet \
	  --out $(HW)/stability-paper-realistic-sensors
	test -f $(HW)/gaps.json || $(BIN)/python -m bench.hardware_study gaps $(HW)
	$(BIN)/python -m bench.hardware_study report $(HW) > $(HW)/summary.md
	cat $(HW)/summary.md

clean:
	rm -rf build install log runs .pytest_cache
