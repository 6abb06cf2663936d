# psomdp: every entry point (demo, test, bench) runs through this file, which keeps
# DDS discovery on loopback and installs the pinned dependencies into .venv.
VENV   := .venv
PYTHON := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
MAP    ?= config/maps/rover_6x11.yaml

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: demo test bench clean

$(STAMP): requirements.txt setup.py setup.cfg
	test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PYTHON) -m pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $(STAMP)

demo: $(STAMP)
	$(PYTHON) -m psomdp_ros.demo --map $(MAP)

test: $(STAMP)
	$(PYTHON) -m pytest -q test

bench: $(STAMP)
	$(PYTHON) bench/run_benchmark.py

clean:
	rm -rf $(VENV) build install log *.egg-info .pytest_cache .hypothesis
