# Two commands for a new user: `make demo` runs the main job, `make test` the tests.
# Both create .venv on first use and install the pinned dependencies into it.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.mmtla-installed
PKGS := ros_ws/src/mmtla_control ros_ws/src/trms_sim ros_ws/src/heli_sim
OUT ?= out
# DDS traffic stays on loopback; override on the command line if you need to.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 42

.PHONY: demo test test-load lint bench experiment venv clean

venv: $(STAMP)

$(STAMP): requirements.txt constraints.txt $(foreach p,$(PKGS),$(p)/setup.py)
	@$(PYTHON) -c 'import sys; v = sys.version_info; sys.exit(0 if (3, 11) <= v[:2] <= (3, 13) else "mmtla needs Python 3.11-3.13 (the ROS 2 Jazzy wheels), found %d.%d; set PYTHON=python3.x" % v[:2])'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt -c constraints.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e $(p))
	$(PY) -m mmtla_control.compile
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mmtla-sim tables --json $(OUT)/tables.json --plots $(OUT)/plots
	$(MAKE) --no-print-directory experiment

experiment: $(STAMP)
	rm -rf $(OUT)/experiment
	$(VENV)/bin/mmtla-experiment --plant trms --scenario trms_step --scheme compare --out $(OUT)/experiment

test: $(STAMP)
	$(PY) -m pytest

# the node, fault, replay and experiment tests beside a bounded busy-loop keeping one core
# busy (a shared, noisy CI machine): they wait for what they need, not for a time
test-load: $(STAMP)
	timeout 2700 sh -c 'while :; do :; done' & busy=$$!; \
	$(PY) -m pytest -p no:cacheprovider tests/test_nodes_lockstep.py tests/test_faults.py \
	    tests/test_experiment.py tests/test_replay.py tests/test_bag_readers.py; rc=$$?; \
	kill $$busy 2>/dev/null; exit $$rc

lint: $(STAMP)
	$(VENV)/bin/ruff check ros_ws scripts tests

bench: $(STAMP)
	$(PY) scripts/bench_core.py
	$(PY) scripts/bench_mimo.py --plant trms
	$(PY) scripts/bench_mimo.py --plant heli

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
