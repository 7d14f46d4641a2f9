# Two commands do all the set-up on a fresh machine:
#   make run    venv + install + the app on the simulator (prints the URL)
#   make test   venv + test extra + Debian's chromium, then the whole suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
ARGS ?=

.PHONY: run test bench eval pose lint chromium install install-test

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

# Debian's chromium for the browser tests, opencv-doc for the real chessboard photographs
chromium:
	@{ command -v chromium >/dev/null 2>&1 && [ -f /usr/share/doc/opencv-doc/examples/data/left01.jpg ]; } || \
	  { $(SUDO) apt-get update -q && $(SUDO) apt-get install -y -q chromium opencv-doc; }

run: $(VENV)/.installed
	$(VENV)/bin/omniteleop $(ARGS)

test: $(VENV)/.installed-test chromium
	$(PY) -m pytest -q

bench: $(VENV)/.installed-test
	$(PY) -m tests.bench.bench_foundation
	$(PY) -m tests.bench.bench_tracker

# OpenCV's contrib trackers (CSRT, KCF) live in their own venv: never beside
# opencv-python-headless in the app's
.venv-peers/.installed:
	$(PYTHON) -m venv .venv-peers
	.venv-peers/bin/python -m pip install -q numpy opencv-contrib-python-headless
	touch $@

pose: $(VENV)/.installed-test
	$(PY) -m tests.bench.pose_experiment

eval: $(VENV)/.installed-test .venv-peers/.installed
	$(PY) -m tests.bench.tracker_suite

lint: $(VENV)/.installed-test
	$(VENV)/bin/ruff check app drivers tracking tests
