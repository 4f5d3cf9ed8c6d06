# Two commands do all set-up on a fresh machine:  make run   and   make test
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell sha1sum requirements.txt | cut -c1-12)
BUILD_STAMP := install/.built
SOURCES := $(shell find sph_ros config launch rviz -type f -not -path '*/__pycache__/*') setup.py setup.cfg package.xml
# DDS discovery stays on this machine
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_DOMAIN_ID ?= 42

.PHONY: run test build bench bench-peers clean

$(STAMP): requirements.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $(VENV)/COLCON_IGNORE
	rm -f $(VENV)/.installed-* && touch $@

# Numba keys a cached function on its own file only: a kernel inlined from another module
# that changed would be served stale, so a rebuild starts the installed cache afresh, then
# fills it with the default scene's kernels (a first step of it, and one under PCISPH, its live
# alternative: compiled on the first switch, they froze the node for tens of seconds), so that
# the node's first start and first switch do not wait for them. The installed executables run
# from an unsourced shell too (as the acceptance probes start them): their interpreter, the
# venv's, finds the installed package through a .pth file, and the package its scenes in the
# install's share folder
$(BUILD_STAMP): $(STAMP) $(SOURCES)
	source $(VENV)/bin/activate && colcon --log-base log build
	$(PY) -c 'import pathlib, sys, sysconfig; v = "python%d.%d" % sys.version_info[:2]; \
	  pathlib.Path(sysconfig.get_paths()["purelib"], "sph_ros_install.pth").write_text( \
	  str(pathlib.Path("install/sph_ros/lib", v, "site-packages").resolve()) + "\n")'
	find install -name '*.nbi' -delete -o -name '*.nbc' -delete
	source $(VENV)/bin/activate && source install/setup.bash && \
	  install/sph_ros/lib/sph_ros/simulate --seconds 0.001 --report-every 0.001 && \
	  install/sph_ros/lib/sph_ros/simulate --seconds 0.001 --report-every 0.001 --pressure-solver pcisph
	touch $@

build: $(BUILD_STAMP)

# the main job: the tank node with the default scene, recording MCAP and Rerun into a run
# folder, until Ctrl-C (or DURATION=seconds)
RUN_DIR ?= runs/$(shell date +%Y%m%d-%H%M%S)
run: build
	mkdir -p $(RUN_DIR) && echo "run folder: $(RUN_DIR) (tank.mcap, tank.rrd)"
	source $(VENV)/bin/activate && source install/setup.bash && \
	  $(if $(DURATION),timeout --preserve-status -s INT $(DURATION)) install/sph_ros/lib/sph_ros/tank \
	  --ros-args --params-file config/tank.yaml -p mcap_path:=$(RUN_DIR)/tank.mcap -p rerun:=$(RUN_DIR)/tank.rrd
	@if [ -e $(RUN_DIR)/tank.mcap ]; then \
	  echo "recorded: $(RUN_DIR)/tank.mcap $(RUN_DIR)/tank.rrd  (replay: install/sph_ros/lib/sph_ros/replay $(RUN_DIR)/tank.mcap; view: .venv/bin/rerun $(RUN_DIR)/tank.rrd)"; \
	else echo "nothing recorded: the node stopped before its solver was ready (the first start compiles; run longer)"; fi

test: build
	$(VENV)/bin/ruff check sph_ros test tools launch
	source $(VENV)/bin/activate && source install/setup.bash && cd test && python -m pytest -q -p no:cacheprovider .

bench: build
	source $(VENV)/bin/activate && source install/setup.bash && install/sph_ros/lib/sph_ros/bench --particles 20000

# sph_ros against SPlisHSPlasH 2.19 on the same dam break, in one run (its own venv: not a
# requirement of sph_ros)
PEERS := .peers
$(PEERS)/.installed:
	python3 -m venv $(PEERS)
	$(PEERS)/bin/python -m pip install --quiet pysplishsplash==2.19
	touch $@

bench-peers: build $(PEERS)/.installed
	source $(VENV)/bin/activate && source install/setup.bash && python tools/bench_peers.py --peer-python $(PEERS)/bin/python

clean:
	rm -rf build install log
