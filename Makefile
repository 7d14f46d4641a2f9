# Two commands do all the set-up on a fresh machine:
#   make run    venv + install + the app on the simulator (prints the URL)
#   make test   venv + test extra + Debian's chromium, then the whole suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
ARGS ?=

.PHONY: run test bench bench-drivers bench-console bench-fleet eval pose arm waypoints map monitor soak lint system-deps install install-test

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PY) -m pip install -q -e '.[test]'
	touch $@

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

# Debian's chromium for the browser tests, opencv-doc for the real chessboard photographs,
# node + npm for node-mavlink: each checked on its own, only what is missing installed
# (tests/system_deps.sh; its decisions are tested in tests/test_setup.py)
system-deps:
	@sh tests/system_deps.sh

NODE_MAVLINK := tests/drivers/node_mavlink
$(NODE_MAVLINK)/node_modules/.installed: $(NODE_MAVLINK)/package-lock.json | system-deps
	cd $(NODE_MAVLINK) && npm ci --no-audit --no-fund --loglevel=error
	touch $@

run: $(VENV)/.installed
	$(VENV)/bin/omniteleop $(ARGS)

test: $(VENV)/.installed-test system-deps $(NODE_MAVLINK)/node_modules/.installed
	$(PY) -m pytest -q

bench: $(VENV)/.installed-test
	$(PY) -m tests.bench.bench_foundation
	$(PY) -m tests.bench.bench_tracker
	$(PY) -m tests.bench.bench_drivers

bench-drivers: $(VENV)/.installed-test
	$(PY) -m tests.bench.bench_drivers

# calibration on the real photographs against cv2.omnidir, the live pipeline's cost
bench-cameras: $(VENV)/.installed-test .venv-peers/.installed
	$(PY) -m tests.bench.bench_calibration

bench-console: $(VENV)/.installed-test system-deps
	$(PY) -m tests.bench.bench_console

# agents in processes of their own, consoles' links, a TCP proxy between them
bench-fleet: $(VENV)/.installed-test
	$(PY) -m tests.bench.bench_fleet

# OpenCV's contrib trackers (CSRT, KCF) live in their own venv: never beside
# opencv-python-headless in the app's
.venv-peers/.installed:
	$(PYTHON) -m venv .venv-peers
	.venv-peers/bin/python -m pip install -q numpy opencv-contrib-python-headless
	touch $@

pose: $(VENV)/.installed-test
	$(PY) -m tests.bench.pose_experiment

# the arm monitor's figures: accuracy, drift, time per frame, envelope faults
arm: $(VENV)/.installed-test
	$(PY) -m tests.bench.arm_eval

waypoints: $(VENV)/.installed-test
	$(PY) -m tests.bench.nav_eval waypoints

map: $(VENV)/.installed-test
	$(PY) -m tests.bench.nav_eval map

# an hour of the console on the simulator: memory and missed cycles (2 min in make test)
soak: $(VENV)/.installed-test
	$(PY) -m tests.bench.soak --minutes 60

# the monitor room on the simulated arm (http://127.0.0.1:8082/)
monitor: $(VENV)/.installed
	$(PY) -m app.monitor $(ARGS)

eval: $(VENV)/.installed-test .venv-peers/.installed
	$(PY) -m tests.bench.tracker_suite

lint: $(VENV)/.installed-test
	$(VENV)/bin/ruff check app drivers tracking tests
