# Two commands on a fresh machine: `make demo` (set up + main job) and `make test`.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.gear_ros-installed
OUT ?= out
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))$(if $(AMENT_PREFIX_PATH),:$(AMENT_PREFIX_PATH))
export MPLBACKEND ?= Agg
export RERUN_LOG_TIME ?= 0

.PHONY: setup demo test bench config readme clean

setup: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(PY) || python3 -m venv $(VENV)
	# A current pip first: the bundled one would fall back to `setup.py develop` (no PEP 660).
	$(PY) -m pip install --quiet --disable-pip-version-check pip==26.3
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	$(PY) -m gear_ros.ament_layout
	touch $(STAMP)

demo: setup
	$(VENV)/bin/gear-ros demo --out $(OUT)

test: setup
	$(PY) -m pytest -q -p no:cacheprovider $(PYTEST_ARGS)

bench: setup
	$(PY) bench/run_all.py

# Regenerate config/*.yaml from the presets in gear_ros/core/scenarios.py.
config: setup
	$(PY) -c 'from gear_ros.core.scenarios import write_params_files; write_params_files("config")'

# Recompute the claims (about 3 minutes) and rewrite the README's generated figure blocks.
readme: setup
	$(VENV)/bin/gear-ros claims --json --out docs/claims.json
	$(VENV)/bin/gear-ros claims --from-json docs/claims.json --readme README.md

clean:
	rm -rf $(VENV) $(OUT) build install log *.egg-info
