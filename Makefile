# fjr — make targets. Every target that starts rclpy keeps DDS on loopback by default.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv test stress lint demo bench clean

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

clean:
	rm -rf build install log runs .pytest_cache
