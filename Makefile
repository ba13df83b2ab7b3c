# hdif: install, build, test, demo. Every target is idempotent; a second run skips what is done.
#   make test   install what is missing, build, run every test (pytest, gtest, rostest)
#   make demo   install, build, run the closed-loop demo on the simulated proving ground
#   make build  install and build only
# Variables: VENV (Python venv), WS (catkin workspace), JOBS (parallel build jobs). By default
# both live outside the source tree, in ~/.cache/hdif/<clone>-<hash> (`make where` prints it).
SHELL := /bin/bash
ROOT := $(CURDIR)
HDIF_STATE ?= $(shell bash $(ROOT)/tools/paths.sh STATE)
VENV ?= $(HDIF_STATE)/venv
WS ?= $(HDIF_STATE)/ws
JOBS ?= 2
STAMPS := $(HDIF_STATE)/stamps
export HDIF_STATE VENV WS JOBS

.PHONY: all deps build test pytest demo bench clean distclean help where

all: build

help:
	@sed -n '1,9p' Makefile

where:
	@echo "venv:      $(VENV)"; echo "workspace: $(WS)"

$(STAMPS):
	@mkdir -p $@

# Debian packages: re-checked whenever the list changes (a quick dpkg query when all are present).
$(STAMPS)/apt: tools/apt-packages.txt tools/install_apt.sh | $(STAMPS)
	@bash tools/install_apt.sh tools/apt-packages.txt
	@touch $@

$(STAMPS)/venv: requirements.txt tools/make_venv.sh $(STAMPS)/apt
	@bash tools/make_venv.sh $(VENV) requirements.txt
	@touch $@

deps: $(STAMPS)/venv

build: deps
	@bash tools/build.sh

test: build
	@bash tools/run_tests.sh

# Only the ROS-free Python tests (no catkin build needed for most of them).
pytest: deps
	@bash tools/run_tests.sh --pytest-only

demo: build
	@bash tools/demo.sh

# The benchmarks' extra Python packages (reference implementations to compare against).
$(STAMPS)/bench-venv: bench/requirements.txt $(STAMPS)/venv
	@echo "[hdif] installing the benchmarks' Python requirements into $(VENV)"
	@$(VENV)/bin/python3 -m pip install -q --disable-pip-version-check -r bench/requirements.txt 2> >(grep -v "is ignored: it is neither" >&2)
	@touch $@

bench: build $(STAMPS)/bench-venv
	@bash tools/bench.sh

clean:
	rm -rf $(WS)/build $(WS)/devel

distclean:
	rm -rf $(WS) $(VENV) $(STAMPS)
	-rmdir $(HDIF_STATE) 2>/dev/null
