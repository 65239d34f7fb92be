# The whole set-up on a fresh machine: `make run` or `make test` (each builds .venv first).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
BUILD := build
STAMP := $(VENV)/.platoon-setup
MSG_STAMP := $(VENV)/.platoon-msgs
OUT ?= runs

.PHONY: pyc setup run test test-slow test-all test-ci lint typecheck clean msgs bench tools gui-tools

setup: $(STAMP)

# Build tools for platoon_msgs; installed from Debian's packages when missing (CI runs as root).
TOOLS := cmake g++ make
tools:
	@missing=""; for t in $(TOOLS); do command -v $$t >/dev/null 2>&1 || missing="$$missing $$t"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing build tools:$$missing"; \
	  (apt-get update -qq && apt-get install -y -qq cmake g++ make) || { echo "need:$$missing (apt-get failed)"; exit 1; }; \
	fi

# What --sumo-gui needs to open for real in the tests: a virtual X display (Xvfb) and the system
# X11/GL libraries sumo-gui links (the wheel ships FOX, GLU, gl2ps; ldd names the rest).
GUI_PACKAGES := xvfb libx11-6 libxext6 libxrender1 libgl1 libglx-mesa0 libgl1-mesa-dri
gui-tools:
	@command -v Xvfb >/dev/null 2>&1 && ldconfig -p | grep -q 'libGL.so.1 ' || { \
	  echo "installing for sumo-gui: $(GUI_PACKAGES)"; \
	  (apt-get update -qq && apt-get install -y -qq $(GUI_PACKAGES)) || { echo "need: $(GUI_PACKAGES) (apt-get failed)"; exit 1; }; }

$(VENV)/.deps: requirements.txt constraints.txt | tools
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] >= (3, 10), "Python >= 3.10 needed"' 
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt -c constraints.txt
	@touch $@

# platoon_msgs: plain CMake + rosidl against the venv, installed into the venv itself.
$(MSG_STAMP): $(VENV)/.deps $(wildcard msg_schemas/msg/*.msg) msg_schemas/CMakeLists.txt msg_schemas/package.xml
	@rm -rf $(BUILD)/platoon_msgs && mkdir -p $(BUILD)
	CMAKE_PREFIX_PATH=$(abspath $(VENV)) AMENT_PREFIX_PATH=$(abspath $(VENV)) PATH=$(abspath $(VENV))/bin:$$PATH \
	  cmake -S msg_schemas -B $(BUILD)/platoon_msgs -DCMAKE_INSTALL_PREFIX=$(abspath $(VENV)) \
	  -DPython3_EXECUTABLE=$(abspath $(PY)) -DBUILD_TESTING=OFF > $(BUILD)/platoon_msgs.log 2>&1 \
	  || (tail -30 $(BUILD)/platoon_msgs.log; exit 1)
	cmake --build $(BUILD)/platoon_msgs -j2 >> $(BUILD)/platoon_msgs.log 2>&1 || (tail -30 $(BUILD)/platoon_msgs.log; exit 1)
	cmake --install $(BUILD)/platoon_msgs >> $(BUILD)/platoon_msgs.log 2>&1 || (tail -30 $(BUILD)/platoon_msgs.log; exit 1)
	@touch $@

$(STAMP): $(MSG_STAMP) setup.py package.xml
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@$(PY) -c 'import platoon_msgs.msg, platoon_ros; print("setup ok")' 2>/dev/null \
	  || $(PY) -c 'import platoon_msgs.msg, platoon_ros'
	@touch $@

msgs: $(MSG_STAMP)

# make run DOMAIN=42: both demo runs on ROS_DOMAIN_ID 42 (default: an exported one, else a free one)
run: setup
	$(VENV)/bin/platoon demo --out $(OUT)$(if $(DOMAIN), --domain-id $(DOMAIN))

# -rs: every skip prints its reason (e.g. no tc netem in this kernel)
# ruff (settings in pyproject.toml): lint and format, checked before the tests
# mypy (settings in pyproject.toml): strict for model/ and the scenario, checked for the rest
lint: setup
	$(VENV)/bin/ruff check -q .
	$(VENV)/bin/ruff format --check -q .
	$(VENV)/bin/mypy

typecheck: setup
	$(VENV)/bin/mypy

# Bytecode for the package, written once: with PYTHONDONTWRITEBYTECODE set (as on CI's machines) an
# editable install is never cached, and every world and vehicle process would compile it again.
pyc: setup
	@$(PY) -m compileall -q -j 0 platoon_ros

test: setup lint gui-tools pyc
	$(PY) -m pytest -q -rs -m "not slow" test

test-slow: setup gui-tools pyc
	$(PY) -m pytest -q -rs -m slow --durations=10 test

test-all: setup gui-tools pyc
	$(PY) -m pytest -q -rs test

# what CI runs (.ci/run): the fast set, then the slow set (docs/design/testing.md has the budget)
test-ci: test test-slow

# the benchmark, then issue 11's side-by-side check against 4c2e78a (before the kernel rebuild): the
# engine (bench/engine_ab.py) and the ROS runtime (bench/ab_runtime.py), ratios of alternated runs
BENCH_BASE ?= 4c2e78a
bench: setup pyc
	$(PY) bench/run.py
	$(PY) bench/engine_ab.py $(BENCH_BASE) HEAD --rounds 9 --repeats 5 --json bench/engine_ab.json
	$(PY) bench/ab_runtime.py --a $(BENCH_BASE) --b HEAD --repeats 7 --steps 1000 --short 100 --json bench/ab_results.json

clean:
	rm -rf $(BUILD) $(VENV) runs
