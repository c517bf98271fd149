# fjr — make targets. Every target that starts rclpy keeps DDS on loopback by default.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv test stress lint demo bench stability-map clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements.txt
	$(BIN)/pip install -q --no-deps -e .
	touch $(STAMP)

test: venv
	$(BIN)/python -m pytest -q test

# The suite three times from a clean clone of HEAD, then once under a two-core CPU hog (slow).
stress:
	PY=$(PY) bash .ci/stress

lint: venv
	$(BIN)/ruff check .

demo: venv
	$(BIN)/fjr demo

bench: venv
	$(BIN)/pip install -q -r bench/requirements.txt
	$(BIN)/python -m bench

# The README's stability map: Sim 1 over rotor inertia J x control period eps x inductance L
# (72 runs of 20 s, no bags; resumable), reported, and its two heatmaps copied to docs/img.
STABILITY := runs/stability-map
stability-map: venv
	$(BIN)/fjr sweep sim1 --no-bag --out $(STABILITY) \
	  --vary motor.rotor_inertia_kgm2=1e-5,2e-5,5e-5,1e-4,2e-4,4e-4 \
	  --vary control_period_s=0.0005,0.001,0.002,0.005 \
	  --vary motor.inductance_h=2.5e-4,1e-3,4e-3
	$(BIN)/fjr report $(STABILITY) --out $(STABILITY)/report > /dev/null
	cp $(STABILITY)/report/heatmap_chattering_steps_per_s.png docs/img/stability_chatter.png
	cp $(STABILITY)/report/heatmap_max_abs_error_rad.png docs/img/stability_max_error.png

clean:
	rm -rf build install log runs .pytest_cache
