# The two commands of the quick start bootstrap .venv from nothing.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
JS_STAMP := tests/js/node_modules/.installed
NPM := $(shell command -v npm 2>/dev/null)
SCENARIO ?= scenarios/fig5.toml
# Mission time runs this many times faster than wall time (the mission is ~20 s).
TIME_SCALE ?= 10

.PHONY: run run-sitl test lint unit bench simulate clean

$(STAMP): pyproject.toml drone/kernels.c
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# Foxglove's TypeScript MCAP reader, for the cross-reader test (skipped without npm).
$(JS_STAMP): tests/js/package-lock.json
ifneq ($(NPM),)
	$(NPM) ci --prefix tests/js --no-audit --no-fund --loglevel=error
	touch $(JS_STAMP)
else
	@echo "npm not found: tests/test_mcap_js.py will be skipped"
endif

run: $(STAMP)
	$(PY) -m groundstation run $(SCENARIO) --time-scale $(TIME_SCALE)

# The mission flown by ArduCopter SITL (RANGECOVER_SITL: an ArduCopter SITL binary).
SITL_SCENARIO ?= scenarios/fig5_sitl.toml
run-sitl: $(STAMP)
	$(PY) -m groundstation run $(SITL_SCENARIO) --vehicle sitl --time-scale $(TIME_SCALE)

simulate: $(STAMP)
	$(PY) -m groundstation simulate $(SCENARIO)

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy

# The pure tests (computation alone) on every core, a file per worker; then the tests of
# the running system (processes, Zenoh, SITL, deadline loops) one at a time, each with
# the machine to itself as a mission would have it.
unit: $(STAMP) $(JS_STAMP)
	$(PY) -m pytest -q -m pure -n auto --dist loadfile
	$(PY) -m pytest -q -m "not pure"

test: lint unit

bench: $(STAMP)
	$(PY) -m bench

clean:
	rm -rf $(VENV) build *.egg-info
