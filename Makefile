# Two commands: `make run` (set up, run the main scenario headless) and `make test` (set up, test).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

MESA_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri libgles2
PG_PACKAGES := postgresql
RUN_SCENARIO ?= scenarios/paper_corridor.yaml
RUN_OUT ?= runs/$(basename $(notdir $(RUN_SCENARIO)))

.PHONY: run test test-fast test-unit bench lint docs egl postgres setup setup-dev setup-docs clean

run: setup egl
	$(PY) -m agvsim run $(RUN_SCENARIO) --out $(RUN_OUT)

# The tiers (docs/contributing.md has their times): `test` everything, `test-fast` all but the
# tests marked slow, `test-unit` tests/unit alone. pytest-xdist spreads the tests over the cores
# (PYTEST_WORKERS); `--dist loadgroup` with tests/conftest.py's groups keeps each test file in one
# process (its module fixtures made once; tests that compare runs bit for bit compare them within
# one process), except the long tests marked `spread`, which start first, one a worker:
# --no-loadscope-reorder keeps the collection's order (xdist's default puts the biggest groups
# first, and so the one-test `spread` units last, on one worker: the suite's critical path).
# pytest exits 5 when it collects no test: make fails on it like on any other non-zero status.
PYTEST_WORKERS ?= auto
PYTEST_PARALLEL := -n $(PYTEST_WORKERS) --dist loadgroup --no-loadscope-reorder

test: setup-dev egl postgres
	@$(PY) -m pytest -q $(PYTEST_PARALLEL); rc=$$?; [ $$rc -ne 5 ] || echo "pytest collected no tests" >&2; exit $$rc

test-fast: setup-dev egl postgres
	$(PY) -m pytest -q $(PYTEST_PARALLEL) -m "not slow"

test-unit: setup-dev
	$(PY) -m pytest -q tests/unit

# Each benchmark rewrites its row of docs/performance.md's table (benchmarks/record.py).
bench: export AGVSIM_BENCH_DOCS = docs/performance.md
bench: setup egl
	$(PY) benchmarks/bench_physics.py
	$(PY) benchmarks/bench_camera.py
	$(PY) benchmarks/bench_perception.py
	$(PY) benchmarks/bench_loop.py
	$(PY) benchmarks/bench_rerun.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_envs.py
	$(PY) benchmarks/bench_gain_tuning.py
	$(PY) benchmarks/bench_soak.py
	$(PY) benchmarks/bench_bag.py
	$(PY) benchmarks/bench_contact_settings.py
	$(PY) benchmarks/bench_detector.py
	$(PY) benchmarks/bench_profiles.py
	$(PY) benchmarks/bench_laws.py

# ruff over all the Python; mypy over the packages that are typed so far (add a folder here, e.g.
# agvsim/perception, once `mypy` passes on it). Either fails the target on any error.
LINT_PATHS ?= agvsim tests benchmarks scripts examples docs/hooks.py
MYPY_PATHS ?= agvsim/control agvsim/perception

lint: setup-dev
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)
	$(VENV)/bin/mypy $(MYPY_PATHS)

# The documentation site (mkdocs.yml): built into site/ with warnings as errors.
docs: setup-docs
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

setup: $(VENV)/.installed
setup-dev: $(VENV)/.installed-dev
setup-docs: $(VENV)/.installed-docs

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# setuptools says "Editable installation" (an InformationOnly note, shown as a warning) on every
# editable install: that note alone is silenced; a packaging warning still shows.
EDITABLE := PYTHONWARNINGS="ignore:Editable installation" $(PY) -m pip install --quiet -e

$(VENV)/.installed: pyproject.toml | $(VENV)/bin/python
	$(EDITABLE) .
	touch $@

# torch first, pinned: on these machines torch 2.13.0 is a local CPU wheel, while an unpinned
# torch (asked for by stable-baselines3) would fetch several GB of CUDA wheels.
TORCH ?= torch==2.13.0

$(VENV)/.installed-dev: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install --quiet '$(TORCH)'
	$(EDITABLE) '.[dev,tune,distributed,rl,postgres,ros]'
	touch $@ $(VENV)/.installed

$(VENV)/.installed-docs: pyproject.toml | $(VENV)/bin/python
	$(EDITABLE) '.[docs]'
	touch $@

# Headless rendering needs Mesa's EGL (llvmpipe on CPU machines). Install it when missing and we are
# root; otherwise say how.
egl:
	@if ! /sbin/ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1 ' && [ ! -e /usr/lib/x86_64-linux-gnu/libEGL.so.1 ] && [ ! -e /usr/lib/aarch64-linux-gnu/libEGL.so.1 ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "libEGL.so.1 missing: installing $(MESA_PACKAGES)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(MESA_PACKAGES); \
	  else \
	    echo "libEGL.so.1 missing: run  sudo apt-get install -y $(MESA_PACKAGES)"; exit 1; \
	  fi; \
	fi

# The shared-study test of `agvsim tune --storage postgresql://` starts (and stops) its own
# PostgreSQL server from Debian's binaries, as an unprivileged user. Install them when missing and
# we are root; otherwise that test is skipped, and we say how.
postgres:
	@if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 && ! command -v initdb >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "PostgreSQL server missing: installing $(PG_PACKAGES)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(PG_PACKAGES); \
	  else \
	    echo "PostgreSQL server missing (its test will be skipped): run  sudo apt-get install -y $(PG_PACKAGES)"; \
	  fi; \
	fi

clean:
	rm -rf $(VENV) runs site .pytest_cache .hypothesis .ruff_cache *.egg-info
	find agvsim \( -name '*.nbi' -o -name '*.nbc' \) -delete
