# The make script: set-up, FMUs, the main scenario, tests, docs, benchmarks.
# Everything runs in .venv, created on first use from python3.11.

PYTHON_BASE ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
INSTALLED := $(VENV)/.installed
FMU_DIR := build/fmus
SOURCES := $(shell find src fmus -name '*.py' -o -name '*.c' -o -name '*.h')
FMUS_BUILT := $(FMU_DIR)/.built

.PHONY: all setup fmus run test lint docs bench clean

all: fmus

setup: $(INSTALLED)

$(INSTALLED): pyproject.toml
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $@

fmus: $(FMUS_BUILT)

$(FMUS_BUILT): $(INSTALLED) $(SOURCES)
	$(PY) -m cosim.fmi.build --out $(FMU_DIR)
	@touch $@

run: fmus
	$(VENV)/bin/cosim run orchestration/mission.ssd --output results

test: fmus
	$(VENV)/bin/ruff check src fmus tests benchmarks examples
	$(MAKE) docs
	$(PY) -m pytest

lint: $(INSTALLED)
	$(VENV)/bin/ruff check src fmus tests benchmarks examples

# The docs site (mkdocs.yml), into site/. Strict: a broken link or anchor, in docs/ or in
# the README it includes, fails it, and `make test` with it.
docs: $(INSTALLED)
# (not --quiet: with it MkDocs drops the warnings before strict counts them, and passes)
	$(VENV)/bin/mkdocs build --strict --site-dir site

bench: fmus
	$(PY) benchmarks/tether_cost.py
	$(PY) benchmarks/master_overhead.py
	$(PY) benchmarks/mission_wall.py
	$(PY) benchmarks/bridge_cost.py
	$(PY) benchmarks/bridge_instructions.py
	$(PY) benchmarks/study_throughput.py
	$(PY) benchmarks/cli_startup.py
	$(PY) benchmarks/long_lived.py

clean:
	rm -rf build results site benchmarks/results src/cosim/tether/_kernel*.so \
		src/cosim/master/_executor.so
